"""Results: the :class:`~.solution.Solution` container and what is written from it.

:mod:`.solution` (arrays, timings, metadata; save and load; written through
:mod:`ssph_core.files`), :mod:`.chaos` (what the expansion answers: Sobol
indices, the surrogate, samples, quantiles, densities), :mod:`.plotting`
and :mod:`.uq_plots` (PNG plots, optional matplotlib), :mod:`.vtk` (legacy
VTK for ParaView) and :mod:`.netcdf` (xarray Datasets and netCDF, optional
xarray).  New statistics of a finished run and new file formats go here.

May import: :mod:`ssph_core.errors` (and the base modules :mod:`ssph_core.files`, :mod:`ssph_core.memory`,
:mod:`ssph_core.version`), :mod:`ssph_core.stochastic` (the basis a saved
expansion is evaluated in), :mod:`ssph_core.contract` (the registry that
rebuilds its germs), :mod:`ssph_core.geometry` (the domain a plot of scattered particles masks),
:mod:`ssph_core.particles` (interpolation of moving particles onto
fixed points), numpy, scipy (matplotlib, xarray where installed).
Nothing that runs a solver.
"""
