"""Arrays a compiled call reads by address: bound once, not converted at every call.

Numba converts every array argument of a call from its Python object at every call, the more
slowly at the cold caches of a flight cycle (docs/performance.md). A compiled call made every
cycle on arrays fixed for its life (the law's buffers and tables, the plant's context) can take
their addresses instead, as integers, and view them inside (:func:`float_view`,
:func:`complex_view`): an integer costs nothing to convert.

The caller owns the arrays' life: :class:`BoundArrays` keeps a reference to each one it gives
the address of, and the arrays must not be resized in place (``ndarray.resize``) or rebound by
their owner while it lives (the compiled call would read the old memory). Only C-contiguous
float64 and complex128 arrays are taken, so a view of the address by its size is the array.
A :class:`BoundArrays` cannot be copied or pickled, since a copy's addresses would be the
original's arrays.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from numba import carray, njit, types
from numba.extending import intrinsic

_TAKEN = (np.dtype(np.float64), np.dtype(np.complex128))


class BoundArrays:
    """The addresses, sizes and last dimensions of ``arrays`` ((name, array, dtype) each, in
    order), with a reference to each.

    Raises ValueError naming an array that is not a C-contiguous array of its dtype (float64 or
    complex128): a view by the wrong item size would read past its end."""

    def __init__(self, arrays: Sequence[tuple[str, np.ndarray, np.dtype]]) -> None:
        for name, a, dtype in arrays:
            if np.dtype(dtype) not in _TAKEN:
                raise ValueError(f"bound array '{name}': dtype {np.dtype(dtype)} is not one a view "
                                 f"takes (float64, complex128)")
            if not isinstance(a, np.ndarray) or a.dtype != dtype or not a.flags.c_contiguous:
                raise ValueError(f"bound array '{name}': expected a C-contiguous "
                                 f"{np.dtype(dtype)} array, got {type(a).__name__} "
                                 f"{getattr(a, 'dtype', '')} of shape {np.shape(a)}")
        #: the arrays, kept alive while their addresses are in use
        self.arrays = tuple(a for _, a, _ in arrays)
        #: the names, in order
        self.names = tuple(name for name, _, _ in arrays)
        #: [address, size, last dimension] of each array, flattened (int64 each; the last
        #: dimension of a 0-d array is 1)
        self.words = tuple(w for a in self.arrays
                           for w in (a.ctypes.data, a.size, a.shape[-1] if a.ndim else 1))

    def __reduce_ex__(self, protocol):
        """Refused: the addresses are this object's arrays' in this process; a copy (or an
        unpickled one) would hand a compiled call another object's memory, or none."""
        raise TypeError(f"bound arrays {', '.join(self.names)}: their addresses cannot be "
                        "copied or pickled; build the object that binds them anew")


def _pointer_intrinsic(dtype):
    @intrinsic
    def pointer(typingctx, address):
        if not isinstance(address, types.Integer):
            return None
        sig = types.CPointer(dtype)(address)

        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], context.get_value_type(signature.return_type))

        return sig, codegen

    return pointer


_float_pointer = _pointer_intrinsic(types.float64)
_complex_pointer = _pointer_intrinsic(types.complex128)


@njit(cache=True, fastmath=False)
def float_view(address, size):
    """In compiled code: the (size,) float64 array at ``address`` (a :class:`BoundArrays`
    array's address and size); reshape it to the array's own shape."""
    return carray(_float_pointer(address), (size,))


@njit(cache=True, fastmath=False)
def complex_view(address, size):
    """In compiled code: the (size,) complex128 array at ``address``, as :func:`float_view`."""
    return carray(_complex_pointer(address), (size,))

