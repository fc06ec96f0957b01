"""Blocks' arrays packed into one buffer, so that a compiled step takes a controller whole.

A controller is a sequence of blocks (reference, SMCs, allocation terms, observer, slip SMC,
distributor, ABS/TCS...), each a compiled kernel over its own parameter and state arrays.
Passing every array to a compiled step would cost about 0.1 us of numba dispatch per array
per call; :class:`Packed` concatenates them into one float64 buffer and rebinds each block's
array to its view in it, so the Python objects and a compiled caller share the same memory
(a block's Python method and the compiled loop advance the same state). ``offsets`` is an
int64 array of rows ``[start, end, rows, cols]``, one per block in the order of :meth:`add`;
:func:`view` and :func:`view2` read a block back inside numba.
"""

from __future__ import annotations

import numpy as np
from numba import njit


class Packed:
    """Builder: ``i = pk.add(arr)`` for each block, then ``buf, offs = pk.build()``."""

    def __init__(self) -> None:
        self._parts: list[np.ndarray] = []

    def add(self, arr: np.ndarray | float | list[float]) -> int:
        """Append one block (any shape: stored row-major); returns its index."""
        a = np.ascontiguousarray(np.asarray(arr, dtype=np.float64))
        self._parts.append(a)
        return len(self._parts) - 1

    def build(self) -> tuple[np.ndarray, np.ndarray]:
        sizes = [p.size for p in self._parts]
        buf = np.zeros(max(sum(sizes), 1))
        offs = np.zeros((len(self._parts), 4), dtype=np.int64)
        k = 0
        for i, p in enumerate(self._parts):
            buf[k:k + p.size] = p.ravel()
            rows, cols = (p.shape[0], p.shape[1]) if p.ndim == 2 else (p.size, 1)
            offs[i] = (k, k + p.size, rows, cols)
            k += p.size
        return buf, offs


def host_view(buf: np.ndarray, offs: np.ndarray, i: int) -> np.ndarray:
    """Block ``i`` of a packed buffer as a numpy view (2-D blocks with their shape)."""
    a, b, r, c = (int(x) for x in offs[i])
    v = buf[a:b]
    return v.reshape(r, c) if c != 1 else v


@njit(cache=True, inline="always")
def view(buf: np.ndarray, offs: np.ndarray, i: int) -> np.ndarray:
    """Block ``i`` as a 1-D view (inside numba)."""
    return buf[offs[i, 0]:offs[i, 1]]


@njit(cache=True, inline="always")
def view2(buf: np.ndarray, offs: np.ndarray, i: int) -> np.ndarray:
    """Block ``i`` as a 2-D view with its stored shape (inside numba)."""
    return buf[offs[i, 0]:offs[i, 1]].reshape((offs[i, 2], offs[i, 3]))
