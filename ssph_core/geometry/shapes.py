"""Domains as signed distances: primitives, their set operations, and the wall pieces ghosts mirror across.

A :class:`Geometry` is a signed distance ``φ(x)`` (negative inside, zero on the
boundary) built from primitives — :class:`Ball` (a disc in 2-D, an interval in
1-D), :class:`HalfSpace` (``n·x ≤ b``), a box (the intersection of 2d half-spaces)
and a 2-D polygon (the intersection, or for a non-convex polygon the exact
distance, of its edges) — combined left to right by union (``min``),
intersection (``max``) and difference (``max(φ_A, −φ_B)``).

The boundary is a set of **pieces**: each primitive's own surface with its
outward normal, flipped where a difference subtracts it.  Ghost particles
(:func:`ssph_core.particles.walls.piece_ghosts`) are mirrored across the pieces,
``x_g = x − 2 φ_k(x) ∇φ_k(x)`` (the local boundary normal; Vela et al. 2019 for
smoothly curved walls), and kept where the foot of the mirror,
``x − φ_k(x) ∇φ_k(x)``, lies on the domain's boundary: a piece that another
primitive covers (the part of a disc inside a union) grows no ghosts.  A box is
its 2d faces, so the box domains' walls (with their corner ghosts, mirrored
across two faces) are the special case of flat, orthogonal pieces.

Each piece also gives the volume ratio of its mirror map, ``|det ∂x_g/∂x|`` —
``((2R − r)/r)^{d−1}`` across a sphere of radius R — so that the ghosts of a
curved wall fill the space outside it as densely as their mirrors fill the
inside.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


class Piece:
    """One smooth part of the boundary: a signed distance to its own surface and its mirror map.

    ``distance(x)`` is negative on the domain's side; ``normal(x)`` is its
    gradient (unit, outward).
    """

    def distance(self, x: np.ndarray) -> np.ndarray:
        """Signed distance (N,) to the piece's surface, negative on the domain's side."""
        raise NotImplementedError

    def normal(self, x: np.ndarray) -> np.ndarray:
        """Unit outward normal (N, d): the gradient of :meth:`distance`."""
        raise NotImplementedError

    def volume_ratio(self, x: np.ndarray) -> np.ndarray:
        """``|det ∂mirror/∂x|`` (N,): a ghost's volume over its mirror's."""
        return np.ones(x.shape[0])

    def project(self, x: np.ndarray) -> np.ndarray:
        """The foot of each point on the surface, ``x − φ ∇φ`` (N, d)."""
        return x - self.distance(x)[:, None] * self.normal(x)

    def mirror(self, x: np.ndarray) -> np.ndarray:
        """The mirror image of each point across the surface, ``x − 2 φ ∇φ`` (N, d)."""
        return x - 2.0 * self.distance(x)[:, None] * self.normal(x)

    def flipped(self) -> "Piece":
        """The same surface with the domain on its other side."""
        return Flipped(self)

    #: The smallest radius of curvature (inf for a flat piece): mirrors reach no farther than this.
    reach = float("inf")
    #: The unit normal of a plane (None for any other piece): planes at right angles make corner ghosts.
    flat_normal = None
    #: How far from the boundary a foot on this piece may be found (0: the geometry's round-off).
    foot_tolerance = 0.0

    def describe(self) -> str:
        """A short description for messages."""
        return type(self).__name__


@dataclass(frozen=True)
class HalfSpacePiece(Piece):
    """The plane ``n·x = b`` with the domain on ``n·x < b`` (``n`` unit)."""

    n: np.ndarray
    b: float

    @property
    def flat_normal(self):
        """The plane's unit normal."""
        return self.n

    def distance(self, x):
        """Signed distance (N,) of points (N, d), negative on the domain's side."""
        return x @ self.n - self.b

    def normal(self, x):
        """Unit outward normal (N, d), the gradient of the distance."""
        return np.broadcast_to(self.n, x.shape).copy()


@dataclass(frozen=True)
class SpherePiece(Piece):
    """The sphere ``|x − c| = R`` with the domain inside."""

    c: np.ndarray
    r: float

    def distance(self, x):
        """Signed distance (N,) of points (N, d), negative on the domain's side."""
        return np.linalg.norm(x - self.c, axis=1) - self.r

    def normal(self, x):
        """Unit outward normal (N, d), the gradient of the distance."""
        dx = x - self.c
        norm = np.linalg.norm(dx, axis=1)
        return dx / np.where(norm > 0, norm, 1.0)[:, None]

    @property
    def reach(self):
        """The radius: a mirror from farther in than R would cross the centre."""
        return self.r

    def describe(self):
        """A short description for messages."""
        return f"the sphere of radius {self.r:g} about {self.c.tolist()}"

    def volume_ratio(self, x):
        # r ↦ 2R − r along each ray from the centre: the volume element r^{d−1} dr scales by ((2R − r)/r)^{d−1}
        """``|det ∂mirror/∂x|`` (N,): a ghost's volume over its mirror's."""
        rad = np.linalg.norm(x - self.c, axis=1)
        ratio = np.abs(2.0 * self.r - rad) / np.where(rad > 0, rad, np.inf)
        return ratio ** (x.shape[1] - 1)


@dataclass(frozen=True)
class Flipped(Piece):
    """A piece with the domain on its other side (subtracted by a difference)."""

    piece: Piece

    def distance(self, x):
        """Signed distance (N,) of points (N, d), negative on the domain's side."""
        return -self.piece.distance(x)

    def normal(self, x):
        """Unit outward normal (N, d), the gradient of the distance."""
        return -self.piece.normal(x)

    def volume_ratio(self, x):
        """``|det ∂mirror/∂x|`` (N,): a ghost's volume over its mirror's."""
        return self.piece.volume_ratio(x)

    @property
    def reach(self):
        """The flipped piece's reach."""
        return self.piece.reach

    @property
    def flat_normal(self):
        """The flipped plane's normal (None if the piece is not a plane)."""
        n = self.piece.flat_normal
        return None if n is None else -n

    @property
    def foot_tolerance(self):
        """The flipped piece's."""
        return self.piece.foot_tolerance

    def describe(self):
        """A short description for messages."""
        return self.piece.describe()

    def flipped(self):
        """The same surface with the domain on its other side."""
        return self.piece


@dataclass(frozen=True)
class PointCloudPiece(Piece):
    """A wall given as points on it with outward normals (a scan, a CAD export).

    The distance of x is ``(x − b)·n_b`` for its nearest wall point b (scipy's
    cKDTree): the tangent plane there, so the mirror map is that of a plane.
    """

    points: np.ndarray
    normals: np.ndarray
    tree: object = field(compare=False, repr=False, default=None)

    def __post_init__(self):
        from scipy.spatial import cKDTree
        norm = np.linalg.norm(self.normals, axis=1)
        object.__setattr__(self, "normals", self.normals / norm[:, None])
        object.__setattr__(self, "tree", cKDTree(self.points))

    @property
    def foot_tolerance(self):
        """The largest spacing of neighbouring wall points: a foot on one tangent plane, measured from another
        wall point's, is off by far less than this."""
        if self.points.shape[0] < 2:
            return 0.0
        return float(self.tree.query(self.points, k=2)[0][:, 1].max())

    def _nearest(self, x):
        return self.tree.query(x)[1]

    def distance(self, x):
        """Signed distance (N,) of points (N, d), negative on the domain's side."""
        k = self._nearest(x)
        return np.einsum("nd,nd->n", x - self.points[k], self.normals[k])

    def normal(self, x):
        """Unit outward normal (N, d), the gradient of the distance."""
        return self.normals[self._nearest(x)].copy()


class Geometry:
    """A domain: its signed distance (negative inside) and its boundary pieces."""

    dim: int

    def distance(self, x: np.ndarray) -> np.ndarray:
        """Signed distance (N,), negative inside (exact at the boundary; a bound elsewhere for set operations)."""
        raise NotImplementedError

    def pieces(self) -> list[Piece]:
        """The boundary's smooth pieces, oriented with the domain on their negative side."""
        raise NotImplementedError

    def contains(self, x: np.ndarray) -> np.ndarray:
        """Boolean (N,): strictly inside."""
        return self.distance(np.asarray(x, float)) < 0.0


@dataclass(frozen=True)
class Ball(Geometry):
    """``|x − center| < radius`` (a disc in 2-D)."""

    center: np.ndarray
    radius: float

    @property
    def dim(self):
        """Spatial dimension d."""
        return self.center.size

    def distance(self, x):
        """Signed distance (N,) of points (N, d), negative on the domain's side."""
        return np.linalg.norm(np.asarray(x, float) - self.center, axis=1) - self.radius

    def pieces(self):
        """The boundary pieces, the domain on their negative side."""
        if self.dim == 1:     # an interval: its two end points
            c, r = float(self.center[0]), self.radius
            return [HalfSpacePiece(np.array([1.0]), c + r), HalfSpacePiece(np.array([-1.0]), -(c - r))]
        return [SpherePiece(self.center, self.radius)]


@dataclass(frozen=True)
class HalfSpace(Geometry):
    """``normal · x < offset`` (``normal`` normalised on construction)."""

    normal: np.ndarray
    offset: float

    def __post_init__(self):
        norm = float(np.linalg.norm(self.normal))
        object.__setattr__(self, "normal", np.asarray(self.normal, float) / norm)
        object.__setattr__(self, "offset", float(self.offset) / norm)

    @property
    def dim(self):
        """Spatial dimension d."""
        return self.normal.size

    def distance(self, x):
        """Signed distance (N,) of points (N, d), negative on the domain's side."""
        return np.asarray(x, float) @ self.normal - self.offset

    def pieces(self):
        """The boundary pieces, the domain on their negative side."""
        return [HalfSpacePiece(self.normal, self.offset)]


@dataclass(frozen=True)
class Combined(Geometry):
    """``left`` combined with ``right`` by ``op``: "union", "intersection" or "difference"."""

    left: Geometry
    right: Geometry
    op: str

    @property
    def dim(self):
        """Spatial dimension d."""
        return self.left.dim

    def distance(self, x):
        """Signed distance (N,) of points (N, d), negative on the domain's side."""
        a, b = self.left.distance(x), self.right.distance(x)
        if self.op == "union":
            return np.minimum(a, b)
        if self.op == "intersection":
            return np.maximum(a, b)
        return np.maximum(a, -b)

    def pieces(self):
        """The boundary pieces, the domain on their negative side."""
        right = self.right.pieces()
        if self.op == "difference":
            right = [p.flipped() for p in right]
        return self.left.pieces() + right


@dataclass(frozen=True)
class Polygon(Geometry):
    """A simple 2-D polygon (vertices in order, either orientation): exact signed distance, edges as pieces."""

    vertices: np.ndarray

    def __post_init__(self):
        v = np.asarray(self.vertices, float)
        area = 0.5 * np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1])
        object.__setattr__(self, "vertices", v if area > 0 else v[::-1].copy())   # counter-clockwise

    dim = 2

    def distance(self, x):
        """Signed distance (N,) of points (N, d), negative on the domain's side."""
        x = np.asarray(x, float)
        v, w = self.vertices, np.roll(self.vertices, -1, axis=0)
        e = w - v                                                            # (E, 2)
        rel = x[:, None, :] - v[None]                                        # (N, E, 2)
        t = np.clip(np.einsum("nek,ek->ne", rel, e) / np.einsum("ek,ek->e", e, e), 0.0, 1.0)
        d = np.min(np.linalg.norm(rel - t[..., None] * e[None], axis=2), axis=1)
        # winding number for inside (crossings of a ray along +x)
        y0, y1 = v[None, :, 1], w[None, :, 1]
        up = (y0 <= x[:, None, 1]) & (y1 > x[:, None, 1])
        down = (y0 > x[:, None, 1]) & (y1 <= x[:, None, 1])
        side = e[None, :, 0] * rel[..., 1] - e[None, :, 1] * rel[..., 0]     # > 0: x left of the edge
        winding = np.sum(up & (side > 0), axis=1) - np.sum(down & (side < 0), axis=1)
        return np.where(winding != 0, -d, d)

    def pieces(self):
        """The boundary pieces, the domain on their negative side."""
        out = []
        for a, b in zip(self.vertices, np.roll(self.vertices, -1, axis=0)):
            e = b - a
            n = np.array([e[1], -e[0]]) / np.linalg.norm(e)      # outward for a counter-clockwise polygon
            out.append(HalfSpacePiece(n, float(n @ a)))
        return out


def box(lower, upper) -> Geometry:
    """The box ``lower < x < upper`` as the intersection of its 2d faces' half-spaces."""
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    d = lower.size
    out = None
    for a in range(d):
        for sign, bound in ((-1.0, -lower[a]), (1.0, upper[a])):
            n = np.zeros(d)
            n[a] = sign
            half = HalfSpace(n, bound)
            out = half if out is None else Combined(out, half, "intersection")
    return out


@dataclass(frozen=True)
class WallCloud(Geometry):
    """A domain bounded by a point-cloud wall (:class:`PointCloudPiece`): inside where ``(x − b)·n_b < 0``."""

    piece: PointCloudPiece

    @property
    def dim(self):
        """Spatial dimension d."""
        return self.piece.points.shape[1]

    def distance(self, x):
        """Signed distance (N,) of points (N, d), negative on the domain's side."""
        return self.piece.distance(np.asarray(x, float))

    def pieces(self):
        """The boundary pieces, the domain on their negative side."""
        return [self.piece]
