"""Typed pointers from raw addresses inside compiled code (the lockstep's table of arrays).

``f64(address)`` and the others turn an int64 address (``ndarray.ctypes.data``) into a
pointer that ``numba.carray`` makes an array of; the caller checks sizes and keeps the arrays alive.
"""

from __future__ import annotations

from typing import Any

from numba import types
from numba.extending import intrinsic


def pointer(dtype: Any) -> Any:
    """A compiled function ``(address: int64) -> CPointer(dtype)``."""

    @intrinsic
    def to_pointer(typingctx: Any, address: Any) -> Any:
        sig = types.CPointer(dtype)(types.int64)

        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            return builder.inttoptr(args[0], context.get_value_type(types.CPointer(dtype)))

        return sig, codegen

    return to_pointer


f64 = pointer(types.float64)
u64 = pointer(types.uint64)
i64 = pointer(types.int64)
u8 = pointer(types.uint8)
