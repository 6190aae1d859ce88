"""The generic engine: a scene's declared terms become a right-hand side that an integrator marches.

:mod:`.problem` (what a scene defines, immutable), :mod:`.operators` (what is
built from it, lazily, and the record of it), :mod:`.coefficients` (how a bound parameter enters a
term, one class per kind), :mod:`.algebra` (the algebra contract and its
Galerkin and sample implementations), :mod:`.diffusion` (no negative diffusivity), :mod:`.plan` (the typed plan of a
right-hand side, each planning optimisation a named step), :mod:`.rhs` (the executor),
:mod:`.integrate` (time integrators, Alg. 3), :mod:`.motion` (moving particles, Alg. 3
lines 13, 15, 22, in the ALE form), :mod:`.stability` (stable steps
from the spectrum), :mod:`.run` (one state marched: the solver-owned run
state, substeps, splitting, checkpoints), :mod:`.checkpoint`,
:mod:`.resources` (memory guards), :mod:`.runtime` (allocator settings).  A new kind of term, a
new array backend or a new integrator goes here.

May import: :mod:`ssph_core.errors` (and the base modules :mod:`ssph_core.files`, :mod:`ssph_core.memory`,
:mod:`ssph_core.version`), :mod:`ssph_core.contract`,
:mod:`ssph_core.scene`, :mod:`ssph_core.geometry`, :mod:`ssph_core.particles`,
:mod:`ssph_core.stochastic`.
Knows no particular PDE and no stochastic method.
"""
