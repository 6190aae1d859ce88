"""The stochastic discretisation: polynomial chaos bases, random fields, Galerkin products.

Germs and their orthonormal 1-D families from chaospy, multi-index sets,
multivariate bases, projections and Galerkin tensors (:mod:`.basis`, Eq. 9–11,
18–23), Karhunen–Loève and Fourier random fields (:mod:`.kl`, Eq. 29–30), the
numba kernels of the Galerkin products ``E[Φ_i Φ_j Φ_l]`` and couplings
``E[a Φ_i Φ_l]`` (:mod:`.products`) and product kernels generated for one
run's tensor (:mod:`.generated`).  New index sets and new couplings go here.

May import: :mod:`ssph_core.errors` (and the base modules :mod:`ssph_core.files`, :mod:`ssph_core.memory`,
:mod:`ssph_core.version`), numpy, scipy, numba, chaospy.  Knows
nothing of particles' geometry, scenes or PDEs.
"""
