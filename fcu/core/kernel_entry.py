"""Calling a numba kernel's compiled function directly, without the dispatcher (400 Hz path).

Why: a `numba` dispatcher call first works out the numba type of every argument to pick the
specialisation (an array costs ~0.1 µs, a float ~30 ns), which for the core's wide kernels
(`output_stage`: 32 arguments) is about half of the call. A kernel compiled for exactly one
explicit signature has one compiled function; `entry_point(kernel)` returns it. It converts the
arguments as the signature says (an int given for a float64 is converted, a truthy object for a
boolean), but it does not check array dtypes or layouts: only call it with the float64,
C-contiguous arrays the signature names (the controllers' own state arrays).
"""

from __future__ import annotations

from collections.abc import Callable


def entry_point(kernel: Callable) -> Callable:
    """The compiled function of a kernel with one explicit signature (else the kernel itself,
    e.g. under NUMBA_DISABLE_JIT, where `njit` returns the plain function)."""
    signatures = getattr(kernel, "signatures", None)
    overloads = getattr(kernel, "overloads", None)
    if not signatures or len(signatures) != 1 or overloads is None:
        return kernel
    return overloads[signatures[0]].entry_point
