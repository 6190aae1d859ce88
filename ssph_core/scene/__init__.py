"""Scene files: TOML → validated :class:`~.loading.Scene`, and the safe expression language.

:mod:`.loading` reads, defaults, validates and overrides scene files (every
error names its key); :mod:`.expressions` parses the whitelisted expressions a
scene may hold (never executed as Python).  New scene keys go here.

May import: :mod:`ssph_core.errors` (and the base modules :mod:`ssph_core.files`, :mod:`ssph_core.memory`,
:mod:`ssph_core.version`), :mod:`ssph_core.contract` (the registry, to
look up operators and scenes by name), :mod:`ssph_core.stochastic` (to check
distributions), :mod:`ssph_core.geometry` (to check ``domain.shapes``).
"""
