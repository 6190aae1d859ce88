"""Domains beyond boxes: signed-distance geometry, its boundary pieces, and particles that fill it.

:mod:`.shapes` — primitives (ball, half-space, box, polygon, a point-cloud
wall) and their union, intersection and difference, each a signed distance with
the boundary pieces ghost particles mirror across; :mod:`.scene` — a scene's
``domain.shapes`` read into one; :mod:`.fill` — a clipped lattice of particles.

May import: :mod:`ssph_core.errors` (and the base modules), numpy, scipy.
Knows nothing of SPH operators, polynomial chaos or PDEs.
"""
from .fill import clipped_lattice
from .scene import geometry
from .shapes import Ball, Combined, Geometry, HalfSpace, Piece, PointCloudPiece, Polygon, WallCloud, box

__all__ = ["Ball", "Combined", "Geometry", "HalfSpace", "Piece", "PointCloudPiece", "Polygon", "WallCloud",
           "box", "clipped_lattice", "geometry"]
