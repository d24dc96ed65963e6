"""`borrow(a)`: a view of a numba array without its reference-counted owner, for the hot loops.

Why: numba takes and drops a reference on every array a compiled function receives (an atomic
add and subtract on the owner's counter, through a call each) unless its optimiser can pair
them away, which it cannot across the physics' loops and calls. All the model memory's rows
share one owner, so the lockstep step's ~40 array-taking calls (derivative, rotor lanes, RK4
stages) hammered one cache line with serialising atomics: measured with perf, 40 % of the
kernel's time. A borrowed view carries the same data pointer, shape and strides but no owner
(meminfo NULL), so those reference operations return at once.

Rule: a borrowed view is valid only while the array it was taken from is alive, so it must not
escape the kernel call that made it (never return or store it); `advance_mem` and `view_mem`
borrow the rows of the model memory they are given for the duration of the call.
"""

from __future__ import annotations

from numba import types
from numba.extending import intrinsic
from numba.np.arrayobj import make_array, populate_array


@intrinsic
def borrow(typingctx, arr):
    """The array `arr` without its owner: same data, shape and strides; see the module doc."""
    if not isinstance(arr, types.Array):
        return None

    def codegen(context, builder, signature, args):
        aryty = signature.args[0]
        src = make_array(aryty)(context, builder, value=args[0])
        dst = make_array(aryty)(context, builder)
        populate_array(
            dst,
            data=src.data,
            shape=src.shape,
            strides=src.strides,
            itemsize=src.itemsize,
            meminfo=None,
        )
        return dst._getvalue()

    return arr(arr), codegen
