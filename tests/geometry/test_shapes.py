"""Signed-distance geometry: primitives, set operations, pieces and the scene's domain.shapes."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ssph_core.errors import SceneError
from ssph_core.geometry import Ball, Combined, HalfSpace, PointCloudPiece, Polygon, box, clipped_lattice, geometry
from ssph_core.geometry.shapes import SpherePiece

RNG = np.random.default_rng(0)


def _brute_polygon_distance(v, x, samples=4000):
    """Distance to the polygon's edges by dense sampling (an independent check)."""
    pts = []
    for a, b in zip(v, np.roll(v, -1, axis=0)):
        t = np.linspace(0, 1, samples)[:, None]
        pts.append(a + t * (b - a))
    pts = np.concatenate(pts)
    return np.min(np.linalg.norm(x[:, None, :] - pts[None], axis=2), axis=1)


def test_ball_halfspace_and_box_signs_and_distances():
    x = RNG.uniform(-2, 2, (500, 2))
    ball = Ball(np.array([0.2, -0.1]), 0.7)
    assert np.allclose(ball.distance(x), np.linalg.norm(x - [0.2, -0.1], axis=1) - 0.7)
    half = HalfSpace(np.array([0.0, 2.0]), 1.0)         # 2y < 1: normalised to y < 0.5
    assert np.allclose(half.distance(x), x[:, 1] - 0.5)
    b = box([-1, -0.5], [1, 0.5])
    inside = (np.abs(x[:, 0]) < 1) & (np.abs(x[:, 1]) < 0.5)
    assert np.array_equal(b.contains(x), inside)
    # on the inside the intersection of faces is the exact distance to the box
    exact_in = np.minimum(1 - np.abs(x[:, 0]), 0.5 - np.abs(x[:, 1]))
    assert np.allclose(b.distance(x)[inside], -exact_in[inside])


def test_set_operations_combine_the_insides():
    x = RNG.uniform(-1, 1, (2000, 2))
    a, b = Ball(np.zeros(2), 0.8), Ball(np.array([0.5, 0.0]), 0.4)
    ia, ib = a.contains(x), b.contains(x)
    assert np.array_equal(Combined(a, b, "union").contains(x), ia | ib)
    assert np.array_equal(Combined(a, b, "intersection").contains(x), ia & ib)
    assert np.array_equal(Combined(a, b, "difference").contains(x), ia & ~ib)
    # a difference flips the subtracted shape's pieces: the domain on their negative side
    pieces = Combined(a, b, "difference").pieces()
    assert len(pieces) == 2
    hole = pieces[1]
    assert np.allclose(hole.distance(x), -b.distance(x))


@settings(max_examples=15, deadline=None)
@given(st.lists(st.tuples(st.floats(0.2, 1.0), st.floats(0.0, 1.0)), min_size=3, max_size=7))
def test_polygon_distance_matches_dense_sampling(radii_angles):
    # a star-shaped polygon (simple): vertices at increasing angles
    radii = np.array([r for r, _ in radii_angles])
    angles = np.sort(np.array([a for _, a in radii_angles]) * 2 * np.pi + np.arange(len(radii)) * 1e-3)
    if np.any(np.diff(np.concatenate([angles, angles[:1] + 2 * np.pi])) < 1e-2) or \
            np.any(np.diff(np.concatenate([angles, angles[:1] + 2 * np.pi])) > np.pi - 1e-2):
        return      # nearly coincident vertices, or a gap ≥ π that would not enclose the origin
    v = np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=1)
    poly = Polygon(v)
    x = RNG.uniform(-1.2, 1.2, (200, 2))
    d = poly.distance(x)
    assert np.allclose(np.abs(d), _brute_polygon_distance(poly.vertices, x), atol=2e-3)
    MplPath = pytest.importorskip("matplotlib.path").Path      # an independent point-in-polygon test
    inside = MplPath(poly.vertices).contains_points(x)
    far = np.abs(d) > 1e-6
    assert np.array_equal((d < 0)[far], inside[far])


@pytest.mark.parametrize("d", [2, 3])
def test_sphere_piece_mirror_is_an_involution_with_the_jacobian_as_volume_ratio(d):
    piece = SpherePiece(np.full(d, 0.1), 0.6)
    x = 0.1 + RNG.normal(size=(50, d))
    x = 0.1 + 0.6 * (0.7 + 0.25 * RNG.uniform(size=(50, 1))) * x / np.linalg.norm(x, axis=1)[:, None]
    g = piece.mirror(x)
    assert np.allclose(piece.mirror(g), x)
    assert np.allclose(piece.distance(piece.project(x)), 0.0, atol=1e-14)
    assert np.allclose(piece.distance(g), -piece.distance(x))
    eps = 1e-6
    for k in range(5):
        jac = np.stack([(piece.mirror(x[k:k + 1] + eps * e) - piece.mirror(x[k:k + 1] - eps * e))[0] / (2 * eps)
                        for e in np.eye(d)], axis=1)
        assert abs(np.linalg.det(jac)) == pytest.approx(piece.volume_ratio(x[k:k + 1])[0], rel=1e-6)


def test_point_cloud_wall_reproduces_a_disc_near_its_points():
    theta = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    pts = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    piece = PointCloudPiece(pts, 3.0 * pts)            # normals need not be unit
    x = 0.9 * pts[::50]
    assert np.allclose(piece.distance(x), -0.1, atol=1e-5)
    assert np.allclose(piece.mirror(x), 1.1 * pts[::50], atol=1e-4)


def test_clipped_lattice_keeps_the_inside_cell_centres():
    g = Combined(Ball(np.zeros(2), 0.9), Ball(np.zeros(2), 0.3), "difference")
    x, vol = clipped_lattice(g, [40, 40], [-1, -1], [1, 1])
    r = np.linalg.norm(x, axis=1)
    assert np.all((r > 0.3) & (r < 0.9))
    assert np.allclose(vol, 0.05 ** 2)
    assert vol.sum() == pytest.approx(np.pi * (0.81 - 0.09), rel=0.02)      # the annulus' area
    with pytest.raises(SceneError, match="no particle"):
        clipped_lattice(Ball(np.array([5.0, 5.0]), 0.5), [10, 10], [0, 0], [1, 1])


@pytest.mark.parametrize("shapes, match", [
    ([{"kind": "triangle"}], "kind = 'triangle': allowed"),
    ([{"kind": "ball", "center": [0, 0]}], r"shapes\[0\].radius: required"),
    ([{"kind": "ball", "center": [0, 0], "radius": -1}], "must be > 0"),
    ([{"kind": "ball", "center": [0, 0, 0], "radius": 1}], "expected 2 finite numbers"),
    ([{"kind": "ball", "center": [0, 0], "radius": 1, "size": 2}], "unknown key size"),
    ([{"kind": "box", "lower": [0, 0], "upper": [1, 1], "op": "difference"}], "first shape starts"),
    ([{"kind": "box", "lower": [0, 0], "upper": [1, 1]}, {"kind": "box", "lower": [0, 0], "upper": [1, 1],
                                                           "op": "xor"}], r"shapes\[1\].op = 'xor'"),
    ([{"kind": "box", "lower": [1, 0], "upper": [0, 1]}], "must exceed lower"),
    ([{"kind": "polygon", "vertices": [[0, 0], [1, 0]]}], "at least 3"),
    ([{"kind": "halfspace", "normal": [0, 0], "offset": 1}], "must not be zero"),
    ([{"kind": "polygon", "vertices": [[0, 0], [1, 1], [1, 0], [0, 1]]}], "edges 0 and 2 cross"),
    ([{"kind": ["ball"]}], r"kind = \['ball'\]: allowed"),
])
def test_bad_shapes_are_refused_naming_the_key(shapes, match):
    with pytest.raises(SceneError, match=match):
        geometry({"shapes": shapes}, 2)


def test_a_polygon_in_3d_is_refused():
    with pytest.raises(SceneError, match="polygon is 2-D"):
        geometry({"shapes": [{"kind": "polygon", "vertices": [[0, 0], [1, 0], [0, 1]]}]}, 3)
