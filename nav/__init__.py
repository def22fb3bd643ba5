"""Navigation core: depth maps and timestamps in, a steering command out (pure, no clock, no I/O).

Start with :class:`nav.navigator.Navigator`.  Import from the submodules
(``nav.navigator``, ``nav.filter``, ``nav.features``, ``nav.command``, ``nav.config``,
``nav.errors``): this package file imports nothing, so that reading ``nav.errors`` or
``nav.config`` (as the CLI does before the first frame) pays only for what it uses.
"""
