"""alloc-bench allocators: the allocation problem, the registry, and the allocators.

Public names (contracts)::

    from allocators import AllocationProblem, AllocationResult, Allocator, register, get, available
"""

from .base import Allocator
from .problem import AllocationContext, AllocationError, AllocationProblem, AllocationResult, Status
from .registry import RegistryError, available, describe, entries, get, load_plugin, register

__all__ = [
    "AllocationContext",
    "AllocationError",
    "AllocationProblem",
    "AllocationResult",
    "Allocator",
    "RegistryError",
    "Status",
    "available",
    "describe",
    "entries",
    "get",
    "load_plugin",
    "register",
]
