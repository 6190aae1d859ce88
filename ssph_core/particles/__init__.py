"""Particles and the SPH operators on them: the spatial discretisation.

Kernels ``W`` and ``dW/dr`` (:mod:`.kernels`), neighbour pairs (:mod:`.neighbors`,
scipy's cKDTree), particle lattices and the derivative operators as sparse
matrices (:mod:`.sph`: gradient Eq. 47, corrected gradient Eq. 27–28,
Laplacians), ghost particles at Dirichlet walls (:mod:`.walls`, Eq. 26; mirrored
from any positions for moving particles), linear interpolation of scattered
values onto other points (:mod:`.interpolate`), the numba sparse-times-dense
kernels that apply them to all PC columns at once (:mod:`.spmm`), and the
operators of moving particles rebuilt at every stage from neighbour candidates
kept over several steps (:mod:`.verlet`).  New kernels
and irregular domains go here.

May import: :mod:`ssph_core.errors` (and the base modules :mod:`ssph_core.files`, :mod:`ssph_core.memory`,
:mod:`ssph_core.version`), :mod:`ssph_core.geometry` (the wall pieces ghosts mirror
across), numpy, scipy, numba.  Knows nothing of
polynomial chaos, scenes or PDEs.
"""
