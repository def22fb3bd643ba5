"""Keep this folder's slow tests (the soak) out of the default run: they run with ``-m slow``.

``pyproject.toml``'s ``addopts`` deselect it (``-m "not slow and not viewer"``), but a ``-m`` given
on the command line replaces theirs (``-m shared_data``): a slow test here is then still skipped
unless the ``-m`` expression names ``slow``.
"""

from __future__ import annotations

from pathlib import Path

import pytest

_HERE = Path(__file__).parent


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if "slow" in (config.getoption("markexpr") or ""):
        return
    skip = pytest.mark.skip(reason="slow; run with -m slow")
    for item in items:
        if item.get_closest_marker("slow") is not None and _HERE in Path(item.fspath).parents:
            item.add_marker(skip)
