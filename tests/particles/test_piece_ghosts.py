"""Ghosts mirrored across wall pieces (walls.piece_ghosts): boxes as flat pieces, curved walls, corners."""
import itertools

import numpy as np
import pytest

from ssph_core.geometry import Ball, Combined, Polygon, box, clipped_lattice
from ssph_core.particles import sph
from ssph_core.particles.kernels import BUILTIN_KERNELS
from ssph_core.particles.walls import mirror_ghosts, piece_ghosts, with_ghosts

KERNEL = BUILTIN_KERNELS["cubic_spline"]


def lattice_ghosts(p, n_per_axis, radius):
    """An independent reference from lattice indices (the layer ssph built before issue 21): the cells beyond
    the walls within ``radius`` of the box, each the mirror of the cell reflected through the walls it lies
    beyond; its data term by the module's formula, Σ_{S ⊆ M} (−1)^{|M|−|S|} 2^{|S|} g(P_S m)."""
    n_arr = np.asarray(n_per_axis)
    spacing = (p.upper - p.lower) / n_arr
    layers = [int(np.ceil(radius / dx - 0.5 + 1e-12)) for dx in spacing]
    mesh = np.meshgrid(*[np.arange(-k, n + k) for k, n in zip(layers, n_arr)], indexing="ij")
    idx = np.stack([m.ravel() for m in mesh], axis=1)
    idx = idx[np.any((idx < 0) | (idx >= n_arr), axis=1)]
    x = p.lower + (idx + 0.5) * spacing
    gap = np.maximum(np.maximum(p.lower - x, x - p.upper), 0.0)
    keep = np.sqrt(np.sum(gap * gap, axis=1)) < radius
    idx, x = idx[keep], x[keep]
    mirror_idx = np.where(idx < 0, -1 - idx, np.where(idx >= n_arr, 2 * n_arr - 1 - idx, idx))
    mirror = np.ravel_multi_index(tuple(mirror_idx.T), tuple(n_arr))
    beyond = (idx < 0) | (idx >= n_arr)
    wall = np.where(idx < 0, p.lower, p.upper)

    def data_terms(g):
        out = np.zeros(len(x))
        for k in range(len(x)):
            axes = np.flatnonzero(beyond[k])
            for size in range(1, len(axes) + 1):
                for sub in itertools.combinations(axes, size):
                    point = p.x[mirror[k]].copy()
                    point[list(sub)] = wall[k, list(sub)]
                    out[k] += (-1.0) ** (len(axes) - size) * 2.0 ** size * g(point[None])[0]
        return out
    return x, mirror, (-1.0) ** beyond.sum(axis=1), data_terms


def _data_terms(g, data):
    """Σ_s coef_s g(P_s m) per ghost, for a data function of points (K, d)."""
    vals = data(g.points.reshape(-1, g.points.shape[-1])).reshape(g.points.shape[:2])
    return np.einsum("gs,sg->g", g.coef, vals)


def _ghost_values(g, u_real, data):
    return g.sign * u_real[g.mirror] + _data_terms(g, data)


@pytest.mark.parametrize("dim, n", [(1, [12]), (2, [10, 7]), (3, [6, 5, 7])])
def test_a_box_of_flat_pieces_is_the_lattice_ghost_layer(dim, n):
    lower, upper = np.zeros(dim), np.linspace(1.0, 1.5, dim)
    p = sph.lattice(n, lower, upper, [False] * dim, 1.6)
    radius = KERNEL.support * p.h
    geo = box(lower, upper)
    a = piece_ghosts(p, geo.pieces(), geo.distance, radius)
    bx, bmirror, bsign, bdata = lattice_ghosts(p, n, radius)
    key = lambda x, m, s: sorted(zip(map(tuple, np.round(x, 12)), m, s))             # noqa: E731
    assert key(a.x, a.mirror, a.sign) == key(bx, bmirror, bsign)
    data = lambda x: np.sin(3 * x[:, 0]) + x[:, -1] ** 2 + 0.5                      # noqa: E731
    order_a, order_b = np.lexsort(np.round(a.x, 12).T), np.lexsort(np.round(bx, 12).T)
    assert np.allclose(_data_terms(a, data)[order_a], bdata(data)[order_b], atol=1e-13)
    assert np.allclose(a.volume, p.volume[a.mirror])
    m = mirror_ghosts(p, [True] * dim, radius)            # the box scenes' walls: the same pieces
    assert key(m.x, m.mirror, m.sign) == key(a.x, a.mirror, a.sign)


def _annulus(n):
    geo = Combined(Ball(np.zeros(2), 0.9), Ball(np.zeros(2), 0.3), "difference")
    x, vol = clipped_lattice(geo, [n, n], [-1, -1], [1, 1])
    p = sph.ParticleSet(x, vol, 1.6 * 2.0 / n, np.array([-1.0, -1.0]), np.array([1.0, 1.0]), np.zeros(2, bool))
    return geo, p


def test_curved_ghosts_lie_outside_with_their_feet_on_the_circles():
    geo, p = _annulus(40)
    radius = KERNEL.support * p.h
    g = piece_ghosts(p, geo.pieces(), geo.distance, radius)
    assert g.n > 0
    assert np.all(geo.distance(g.x) > 0)
    assert np.all(g.sign == -1)                            # no corners: one mirror each, data 2 g(foot)
    used = np.flatnonzero(g.coef[0])
    assert np.all(g.coef[:, used] == 2.0) and np.all(np.count_nonzero(g.coef, axis=1) == 1)
    feet = g.points[used[0]]
    r_feet = np.linalg.norm(feet, axis=1)
    assert np.all(np.isclose(r_feet, 0.9) | np.isclose(r_feet, 0.3))
    assert np.allclose(g.wall, feet)                       # the midpoint of ghost and mirror is the foot
    # every particle within the support of a circle has its ghost
    r = np.linalg.norm(p.x, axis=1)
    near = np.flatnonzero((0.9 - r < radius) | (r - 0.3 < radius))
    assert set(near.tolist()) == set(g.mirror.tolist())
    # volumes follow the mirror map: larger outside the outer circle, smaller inside the inner one
    outer = np.isclose(r_feet, 0.9)
    assert np.all(g.volume[outer] > p.volume[g.mirror[outer]])
    assert np.all(g.volume[~outer] < p.volume[g.mirror[~outer]])


@pytest.mark.parametrize("n", [24, 48])
def test_the_corrected_gradient_is_exact_on_linear_fields_next_to_curved_walls(n):
    geo, p = _annulus(n)
    g = piece_ghosts(p, geo.pieces(), geo.distance, KERNEL.support * p.h)
    allp = with_ghosts(p, g)
    grads = sph.gradient(allp, KERNEL, True, n_rows=p.n)
    lin = lambda x: 0.3 + 1.7 * x[:, 0] - 0.6 * x[:, 1]                              # noqa: E731
    u = lin(p.x)
    full = np.concatenate([u, _ghost_values(g, u, lin)])
    assert np.allclose(_ghost_values(g, u, lin), lin(g.x), atol=1e-12)   # odd extension of linear data is exact
    assert np.allclose(grads[0] @ full, 1.7, atol=1e-10)
    assert np.allclose(grads[1] @ full, -0.6, atol=1e-10)


def test_the_laplacian_next_to_curved_walls_is_bounded_and_second_order_inside():
    """Inside, the lattice's O(h²); in the wall layer the odd extension leaves an O(1) error that does not
    grow (the solution still converges at second order: docs/geometry.md); without the first-moment
    correction (plain Brookshaw on the irregular real + ghost particles) it grows as h → 0."""
    inner, wall, plain = [], [], []
    f = lambda x: np.sin(2 * x[:, 0]) * np.cos(x[:, 1])                             # noqa: E731
    for n in (24, 48, 96):
        geo, p = _annulus(n)
        g = piece_ghosts(p, geo.pieces(), geo.distance, KERNEL.support * p.h)
        allp = with_ghosts(p, g)
        pairs = sph.rows_of(sph.pairs_for(allp, KERNEL), p.n)
        grads = sph.gradient(allp, KERNEL, True, pairs, n_rows=p.n)
        u = f(p.x)
        full = np.concatenate([u, _ghost_values(g, u, f)])
        away = -geo.distance(p.x) > KERNEL.support * p.h
        err = np.abs(sph.laplacian_brookshaw(allp, KERNEL, pairs, n_rows=p.n, gradient=grads) @ full + 5 * u)
        inner.append(err[away].max())
        wall.append(err[~away].max())
        plain.append(np.abs(sph.laplacian_brookshaw(allp, KERNEL, pairs, n_rows=p.n) @ full + 5 * u)[~away].max())
    assert inner[0] / inner[1] > 3.5 and inner[1] / inner[2] > 3.5
    assert wall[2] <= 1.2 * wall[0]
    assert plain[2] > 3 * plain[0]


def test_corner_ghosts_of_a_rotated_square_mirror_across_both_edges():
    square = Polygon(np.array([[0.5, 0.0], [1.0, 0.5], [0.5, 1.0], [0.0, 0.5]]))
    x, vol = clipped_lattice(square, [40, 40], [0, 0], [1, 1])
    p = sph.ParticleSet(x, vol, 1.6 / 40, np.zeros(2), np.ones(2), np.zeros(2, bool))
    g = piece_ghosts(p, square.pieces(), square.distance, KERNEL.support * p.h)
    corner = g.sign > 0                                   # mirrored twice
    assert corner.any()
    assert np.all(square.distance(g.x) > -1e-12)          # outside, or on the edge with an on-edge particle
    allp = with_ghosts(p, g)
    grads = sph.gradient(allp, KERNEL, True, n_rows=p.n)
    lin = lambda x: 2.0 * x[:, 0] + 3.0 * x[:, 1] - 1.0                              # noqa: E731
    u = lin(p.x)
    assert np.allclose(_ghost_values(g, u, lin), lin(g.x), atol=1e-12)
    full = np.concatenate([u, _ghost_values(g, u, lin)])
    assert np.allclose(grads[0] @ full, 2.0, atol=1e-9) and np.allclose(grads[1] @ full, 3.0, atol=1e-9)


def _key(g):
    return sorted(zip(map(tuple, np.round(g.x, 12)), g.mirror.tolist(), g.sign.tolist()))


def test_pieces_on_one_plane_and_reflex_corners_mirror_each_particle_once():
    """Two boxes of a union with a common face give the single box's ghosts; an L-shape's reflex corner has
    no ghost twice, and no ghost where a real particle is."""
    p = sph.lattice([24, 24], [0, 0], [1, 1], [False, False], 1.6)
    radius = KERNEL.support * p.h
    one = box([0, 0], [1, 1])
    two = Combined(box([0, 0], [0.5, 1]), box([0.5, 0], [1, 1]), "union")
    a = piece_ghosts(p, one.pieces(), one.distance, radius)
    b = piece_ghosts(p, two.pieces(), two.distance, radius)
    assert _key(a) == _key(b)
    ell = Polygon(np.array([[0, 0], [1, 0], [1, 0.5], [0.5, 0.5], [0.5, 1], [0, 1]], float))
    x, vol = clipped_lattice(ell, [24, 24], [0, 0], [1, 1])
    q = sph.ParticleSet(x, vol, p.h, np.zeros(2), np.ones(2), np.zeros(2, bool))
    g = piece_ghosts(q, ell.pieces(), ell.distance, radius)
    pos = np.round(np.concatenate([g.x, q.x]), 12)
    assert len(np.unique(pos, axis=0)) == len(pos)
    # the reflex corner's outside quarter: ghosts there fill it once (volume ≈ its area, not twice it)
    near = np.linalg.norm(g.x - 0.5, axis=1) < 2.6 / 24
    quarter = near & (g.x[:, 0] > 0.5) & (g.x[:, 1] > 0.5)
    area = np.pi * (2.6 / 24) ** 2 / 4
    assert g.volume[quarter].sum() == pytest.approx(area, rel=0.35)


def test_only_right_angled_flat_corners_get_corner_ghosts():
    tri = Polygon(np.array([[0.05, 0.05], [0.95, 0.05], [0.5, 0.85]]))
    x, vol = clipped_lattice(tri, [30, 30], [0, 0], [1, 1])
    p = sph.ParticleSet(x, vol, 1.6 / 30, np.zeros(2), np.ones(2), np.zeros(2, bool))
    g = piece_ghosts(p, tri.pieces(), tri.distance, KERNEL.support * p.h)
    assert np.all(g.sign == -1)          # 60° corners: single mirrors only
    assert np.all(tri.distance(g.x) > -1e-12)


def test_a_particle_and_its_coincident_ghost_weigh_as_at_a_tiny_distance():
    """A particle on a wall coincides with its own ghost (r = 0): the Brookshaw weight takes W'(r)/r's limit,
    as for a ghost 1e-13 away, instead of dropping the pair."""
    base = sph.lattice([16], [0.0], [1.0], [False], 1.6)
    mats = []
    for gap in (0.0, 1e-13):
        x = np.concatenate([base.x, base.x[:1] + gap])
        p = sph.ParticleSet(x, np.concatenate([base.volume, base.volume[:1]]), base.h, base.lower, base.upper,
                            base.periodic)
        mats.append(sph.laplacian_brookshaw(p, KERNEL, n_rows=base.n).toarray())
    assert np.allclose(mats[0], mats[1], rtol=1e-6, atol=1e-6 * np.abs(mats[1]).max())


def test_a_coincident_ghost_keeps_its_weight_in_the_corrected_laplacian_and_an_internal_face_has_no_ghosts():
    """The tensor-normalised Brookshaw (shaped domains) gives an r = 0 pair tr A / d, as at 1e-7; a union of
    two boxes whose shared face runs through cell centres has the single box's ghosts (no ghost on the face)."""
    base = sph.lattice([10, 10], [0.0, 0.0], [1.0, 1.0], [False, False], 1.6)
    mats = []
    for gap in (0.0, 1e-9):
        x = np.concatenate([base.x, base.x[:1] + gap])
        p = sph.ParticleSet(x, np.concatenate([base.volume, base.volume[:1]]), base.h, base.lower, base.upper,
                            base.periodic)
        pairs = sph.rows_of(sph.pairs_for(p, KERNEL), base.n)
        grads = sph.gradient(p, KERNEL, True, pairs, n_rows=base.n)
        mats.append(sph.laplacian_brookshaw(p, KERNEL, pairs, n_rows=base.n, gradient=grads).toarray())
    assert np.allclose(mats[0], mats[1], rtol=1e-5, atol=1e-5 * np.abs(mats[1]).max())
    p = sph.lattice([25, 25], [0, 0], [1, 1], [False, False], 1.6)            # centres on x = 0.5
    radius = KERNEL.support * p.h
    one, two = box([0, 0], [1, 1]), Combined(box([0, 0], [0.5, 1]), box([0.5, 0], [1, 1]), "union")
    assert _key(piece_ghosts(p, one.pieces(), one.distance, radius)) == \
        _key(piece_ghosts(p, two.pieces(), two.distance, radius))
