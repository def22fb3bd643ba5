"""nav.fieldcache.LastField: one build per field stop, a rebuild for any other field."""

from __future__ import annotations

import numpy as np

from nav.fieldcache import LastField


def test_the_same_field_is_built_once_and_another_is_rebuilt() -> None:
    built: list[np.ndarray] = []

    def build(field: np.ndarray) -> int:
        built.append(field.copy())
        return int(field.sum())

    cache = LastField(build)
    field = np.zeros((6, 8), bool)
    field[1:5, 2:6] = True
    assert cache(field) == 16 and cache(field.copy()) == 16 and len(built) == 1  # equal bytes: kept
    field[1, 2] = False  # changed in place: another field
    assert cache(field) == 15 and len(built) == 2
    assert cache(field.reshape(8, 6)) == 15 and len(built) == 3  # same bytes, another shape
    assert cache(field.astype(np.uint8)) == 15 and len(built) == 4  # same values, another dtype
