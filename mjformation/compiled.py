"""How the package compiles its inner loops (numba): one signature each, at import, cached;
MuJoCo's C functions, SciPy's LAPACK routines, the process's clock and Python's signal
handlers made callable from them.

numba invalidates a function's on-disk cache when its own file changes, not when a kernel it
calls from another file does: the caller keeps running the old callee. So kernels that call
each other live in one module, and the few called from other files are these small helpers;
after editing one of them, delete the package's ``__pycache__`` directories."""

from __future__ import annotations

import ctypes
import math
from collections.abc import Callable
from typing import Any

import numba
import numpy as np
from llvmlite import binding, ir
from numba import types as nt
from numba.core import cgutils
from numba.extending import intrinsic
from numpy.typing import NDArray

#: POSIX ``CLOCK_MONOTONIC``, the clock of ``time.perf_counter`` on Linux.
_CLOCK_MONOTONIC = 1


@numba.njit(cache=True, nogil=True)
def maximum(a: float, b: float) -> float:
    """``np.maximum(a, b)`` of two floats: nan when either is, else the larger, ``b`` on a tie
    (so a zero's sign is NumPy's)."""
    return a if a != a or a > b else b


@numba.njit(cache=True, nogil=True)
def minimum(a: float, b: float) -> float:
    """``np.minimum(a, b)`` of two floats: nan when either is, else the smaller, ``b`` on a
    tie."""
    return a if a != a or a < b else b


@numba.njit(
    [
        nt.boolean(nt.Array(nt.float64, 1, "A", readonly=True)),
        nt.boolean(nt.Array(nt.float64, 2, "A", readonly=True)),
    ],
    cache=True,
    nogil=True,
)
def all_finite(values: NDArray[np.float64]) -> bool:
    """Whether every entry of ``values`` (1-D or 2-D float64) is finite: ``np.isfinite(values)
    .all()`` without its temporary array (a check on every period's inputs)."""
    for x in values.flat:  # noqa: SIM110 (a loop numba compiles; all() of a generator not)
        if not math.isfinite(x):
            return False
    return True


def jit(*signature: nt.Type, gil: bool = False) -> Callable[[Callable[..., Any]], Any]:
    """Compile at import for exactly ``signature``, cached on disk next to the module; other
    argument types are refused, so no compilation ever lands in a control period. The GIL is
    released while it runs unless ``gil`` (needed to call :func:`signal_raised`)."""
    return numba.njit([signature], cache=True, nogil=not gil)


def link_mujoco(name: str) -> None:
    """Make MuJoCo's C function ``name`` callable from compiled code: its address in the
    library the Python bindings loaded (looked up through their extension module, so wherever
    the library lives), registered under its own name for numba's linker and cache. MuJoCo is
    imported here, so the modules that compile without it (the solver's) do not load it."""
    import mujoco

    _add_symbol(ctypes.CDLL(mujoco._functions.__file__), name)


def _add_symbol(library: ctypes.CDLL, name: str) -> None:
    """Register ``library``'s C function ``name`` under its own name for numba's linker and
    cache, so compiled code can call it."""
    binding.add_symbol(name, ctypes.cast(getattr(library, name), ctypes.c_void_p).value)


def link_scipy_lapack(name: str) -> str:
    """Make SciPy's LAPACK routine ``name`` (as ``scipy.linalg.lapack`` calls it, Fortran
    calling convention: every argument by pointer) callable from compiled code; returns the
    symbol it is registered under for numba's linker and cache (``mjformation_<name>``, so it
    is this library's routine whichever other LAPACK the process holds)."""
    from scipy.linalg import cython_lapack

    capsule = cython_lapack.__pyx_capi__[name]
    api = ctypes.pythonapi
    api.PyCapsule_GetName.restype = ctypes.c_char_p
    api.PyCapsule_GetName.argtypes = [ctypes.py_object]
    api.PyCapsule_GetPointer.restype = ctypes.c_void_p
    api.PyCapsule_GetPointer.argtypes = [ctypes.py_object, ctypes.c_char_p]
    symbol = f"mjformation_{name}"
    binding.add_symbol(symbol, api.PyCapsule_GetPointer(capsule, api.PyCapsule_GetName(capsule)))
    return symbol


_add_symbol(ctypes.CDLL(None), "clock_gettime")  # the C library's


@intrinsic
def _clock(typingctx: Any) -> tuple[Any, Any]:
    """``clock_gettime(CLOCK_MONOTONIC)`` in seconds."""
    sig = nt.float64()

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        i32, i64, f64 = ir.IntType(32), ir.IntType(64), ir.DoubleType()
        timespec = ir.LiteralStructType([i64, i64])
        fn_type = ir.FunctionType(i32, [i32, timespec.as_pointer()])
        fn = cgutils.get_or_insert_function(builder.module, fn_type, "clock_gettime")
        ts = cgutils.alloca_once(builder, timespec)
        builder.call(fn, [ir.Constant(i32, _CLOCK_MONOTONIC), ts])
        sec = builder.sitofp(builder.load(cgutils.gep_inbounds(builder, ts, 0, 0)), f64)
        nsec = builder.sitofp(builder.load(cgutils.gep_inbounds(builder, ts, 0, 1)), f64)
        return builder.fadd(sec, builder.fmul(nsec, ir.Constant(f64, 1e-9)))

    return sig, codegen


@numba.njit(cache=True, nogil=True)
def perf_counter() -> float:
    """``time.perf_counter()`` (s) from compiled code: the same clock (``CLOCK_MONOTONIC``,
    what CPython reads on Linux), so a deadline set in Python is kept inside a kernel."""
    return _clock()  # type: ignore[call-arg]


_add_symbol(ctypes.pythonapi, "PyErr_CheckSignals")  # the Python C API's
_add_symbol(ctypes.pythonapi, "PyErr_Fetch")


def _no_argument_call(name: str, returns: ir.Type) -> Callable[..., Any]:
    """Code generation of a call to the C function ``name()`` (``returns`` int or void; the
    value is the int, or 0)."""

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(returns, []), name)
        result = builder.call(fn, [])
        return result if returns != ir.VoidType() else ir.Constant(ir.IntType(32), 0)

    return codegen


@intrinsic
def _check_signals(typingctx: Any) -> tuple[Any, Any]:
    """``PyErr_CheckSignals()``: Python's pending signal handlers run; -1 when one raised."""
    return nt.int32(), _no_argument_call("PyErr_CheckSignals", ir.IntType(32))


@intrinsic
def _fetch_error(typingctx: Any, error: Any) -> tuple[Any, Any]:
    """``PyErr_Fetch(&error[0], &error[1], &error[2])``: the raised exception's type, value and
    traceback taken out of the interpreter (their addresses, references owned) into the (3,)
    int64 array ``error``; returns 0."""
    sig = nt.int32(error)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        slot = ir.IntType(8).as_pointer().as_pointer()
        fn = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.VoidType(), [slot] * 3), "PyErr_Fetch"
        )
        base = builder.bitcast(
            context.make_array(signature.args[0])(context, builder, args[0]).data, slot
        )
        builder.call(fn, [builder.gep(base, [ir.Constant(ir.IntType(64), i)]) for i in range(3)])
        return ir.Constant(ir.IntType(32), 0)

    return sig, codegen


@numba.njit([nt.boolean(nt.int64[::1])], cache=True)
def signal_raised(error: NDArray[np.int64]) -> bool:
    """Run Python's pending signal handlers (from compiled code holding the GIL: ``jit(...,
    gil=True)``); True when one raised, its exception then held in ``error`` (3,) for
    :func:`raise_fetched` once the compiled code has returned. Ctrl-C then interrupts a long
    compiled loop that calls this with KeyboardInterrupt, or whatever the handler raises."""
    if _check_signals() != 0:  # type: ignore[call-arg]
        _fetch_error(error)
        return True
    return False


def raise_fetched(error: NDArray[np.int64]) -> None:
    """Raise the exception :func:`signal_raised` held in ``error``: restored into the
    interpreter (``PyErr_Restore``, which takes the references), whereupon ctypes raises it."""
    restore = ctypes.pythonapi.PyErr_Restore
    restore.argtypes = [ctypes.c_void_p] * 3
    restore.restype = None
    restore(*(int(address) or None for address in error))
