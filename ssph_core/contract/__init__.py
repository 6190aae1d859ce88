"""The plugin contract: what a PDE plugin declares and how plugins register.

Holds the operator interface (:mod:`.terms`: fields, parameters, derivative
factors, terms, :class:`~.terms.Operator`), the pluggy hook specifications
(:mod:`.hookspecs`), the extreme-case record a plugin may register
(:mod:`.cases`) and the registry that loads built-in and third-party plugins
(:mod:`.registry`).  Plugin authors import these names from ``ssph_core``.

May import: :mod:`ssph_core.errors` (and the base modules :mod:`ssph_core.files`, :mod:`ssph_core.memory`,
:mod:`ssph_core.version`) and the standard library, pluggy.  Nothing
else of the core (the registry loads the built-in plugin modules by name).
"""
