"""Direct entry points of the explicitly typed numba kernels the lockstep loop calls per step.

Why: calling a numba dispatcher resolves the argument types on every call (a typeof per
argument, then the overload match) before it runs the compiled wrapper: ~170 ns plus ~60 ns
per array argument on this project's CI-class machines, a sizeable share of a 400 Hz step's
~6 µs of physics and ~1 µs of sensors. A kernel compiled for one explicit signature has one
compiled wrapper (`entry_point`), and calling that wrapper skips the resolution (~40 % of the
call's overhead). The wrapper still unboxes and checks every argument (a non-number where a
float64 is due raises TypeError / ValueError as the dispatcher would), so only arrays the
caller made itself of the signature's dtype, layout and dimension may be passed to it: the
callers (`VehicleModel`, `SensorSuite`) pass their own arrays and validated view buffers.
"""

from __future__ import annotations

from collections.abc import Callable


def entry_point(kernel: Callable) -> Callable:
    """The compiled wrapper of `kernel`'s one explicit signature, or `kernel` itself.

    Only a kernel declared with exactly one signature qualifies (numba then compiles nothing
    else for it); a lazily compiled kernel, whose first call's types are not a contract, gets
    the dispatcher back, as does anything when numba does not expose the wrapper.
    """
    signatures = getattr(kernel, "signatures", ())
    overloads = getattr(kernel, "overloads", None)
    if len(signatures) != 1 or overloads is None or getattr(kernel, "_can_compile", True):
        return kernel
    compiled = overloads.get(signatures[0])
    entry = getattr(compiled, "entry_point", None)
    return entry if callable(entry) else kernel
