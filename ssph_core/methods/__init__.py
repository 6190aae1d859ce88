"""The stochastic methods on one engine, and the references they are measured against.

:mod:`.solvers` (intrusive S-SPH :func:`solve`, :func:`monte_carlo`,
:func:`collocation`), :mod:`.reference` (exact solutions by quadrature, error
norms, Monte Carlo bands), :mod:`.compare` (S-SPH vs Monte Carlo vs
collocation) and :mod:`.report` (error against run time sweeps).  A new
non-intrusive peer or a new reference goes here.

May import: everything below it — :mod:`ssph_core.engine`,
:mod:`ssph_core.output`, :mod:`ssph_core.scene`, :mod:`ssph_core.stochastic`,
:mod:`ssph_core.geometry`, :mod:`ssph_core.particles`, :mod:`ssph_core.contract`, and the base modules
:mod:`ssph_core.errors`, :mod:`ssph_core.files`, :mod:`ssph_core.version`.
"""
