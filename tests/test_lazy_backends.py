"""Start-up (issue 14): resolving an in-house allocator imports no external solver package; the
external backends load when one of their names is asked for, or when the whole list is."""

import subprocess
import sys

import allocators as A
from allocators import builtins


def _run(code: str) -> str:
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    return p.stdout.strip()


SOLVERS = ("osqp", "clarabel", "proxsuite", "daqp", "quadprog", "piqp", "qpsolvers", "cvxpy",
           "cvxpygen", "scipy.sparse")


def test_in_house_lookup_imports_no_solver():
    code = ("import sys, allocators as A\n"
            "A.get('active_set')(); A.describe('fixed_point')\n"
            f"print([m for m in {SOLVERS!r} if m in sys.modules])\n")
    assert _run(code) == "[]"


def test_backend_imported_when_its_name_is_asked():
    code = ("import sys, allocators as A\n"
            "f = A.get('daqp')\n"
            "print(f.name, 'daqp' in sys.modules, 'osqp' in sys.modules, 'cvxpy' in sys.modules)\n")
    assert _run(code) == "daqp True False False"


def test_prefixed_and_variant_names_load_their_backend():
    code = ("import allocators as A\n"
            "print(A.describe('qpsolvers:osqp')['source'], A.get('cvxpy_wls@clarabel').func.name)\n")
    assert _run(code) == "built-in cvxpy_wls"


def test_every_name_a_backend_registers_is_in_its_table():
    """BACKEND_NAMES is what lets a look-up find a backend without importing it: it must name
    everything the backend modules register."""
    A.available()  # imports them all
    for e in A.entries():
        mod = e.cls.__module__.rpartition(".")[2]
        if mod in builtins.BACKEND_NAMES:
            pats = builtins.BACKEND_NAMES[mod]
            assert any(e.name == p or (p.endswith("*") and e.name.startswith(p[:-1])) for p in pats), \
                (e.name, mod)
    assert set(builtins.BACKEND_NAMES) == set(builtins.OPTIONAL_BACKENDS)


def test_registering_a_backend_name_first_still_clashes():
    """Registering a built-in backend's name before that backend was imported is refused as
    before: the built-in keeps its name."""
    code = ("import allocators as A\n"
            "from allocators.registry import RegistryError\n"
            "try:\n"
            "    A.register('osqp')(type('Mine', (A.Allocator,), {}))\n"
            "except RegistryError as exc:\n"
            "    print('refused', 'registered twice' in str(exc))\n"
            "print(A.describe('osqp')['source'], A.get('osqp').cls.__module__)\n")
    assert _run(code).splitlines() == ["refused True", "built-in allocators.osqp_"]
