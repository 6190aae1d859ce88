"""Results: the :class:`~.solution.Solution` container and what is written from it.

:mod:`.solution` (arrays, timings, metadata; save and load; written through
:mod:`ssph_core.files`), :mod:`.plotting` (PNG line and contour plots, optional
matplotlib) and :mod:`.vtk` (legacy VTK for ParaView).  New statistics of a
finished run and new file formats go here.

May import: :mod:`ssph_core.errors` (and the base modules :mod:`ssph_core.files`,
:mod:`ssph_core.version`), numpy (matplotlib where installed).
Nothing that runs a solver.
"""
