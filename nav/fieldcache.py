"""A value derived from the field stop alone, kept for the last field stop seen.

The SFS stage keeps the field stop it fitted from frame to frame (it is a property of the
optics), so what the navigation derives from the field mask alone (the gates' grid, the
regions' rim and distance map, the score's normalized-convolution weight) is computed once per
field stop rather than per frame.  The field is compared byte for byte; the kept pair is
replaced whole, so a thread never sees half of one.  Pure: no I/O, no clock.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Generic, TypeVar

import numpy as np

T = TypeVar("T")


class LastField(Generic[T]):
    """``build(field)`` for the last field given, rebuilt when another comes.

    Parameters
    ----------
    build : callable
        Derives the value from a field mask; its result must not be changed by the callers.
    """

    def __init__(self, build: Callable[[np.ndarray], T]) -> None:
        self._build = build
        self._last: tuple[tuple, T] | None = None

    def __call__(self, field: np.ndarray) -> T:
        key = (field.shape, field.dtype.str, field.tobytes())
        last = self._last
        if last is not None and last[0] == key:
            return last[1]
        value = self._build(field)
        self._last = (key, value)
        return value
