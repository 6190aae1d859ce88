"""Index sets beyond total degree: their shape, downward closure, Galerkin tensors by brute force, enrichment."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import ssph_core
from ssph_core import SceneError
from ssph_core.stochastic import index_sets
from ssph_core.stochastic.basis import PolynomialBasis, askey_germ, make_distribution, multi_indices, \
    standard_normal_germ, tensor_grid


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 5), st.integers(0, 5), st.lists(st.floats(1.0, 4.0), min_size=5, max_size=5),
       st.floats(0.2, 1.0))
def test_sets_are_downward_closed_subsets_of_total_degree(p, q, weights, s):
    total = multi_indices(p, q)
    np.testing.assert_array_equal(index_sets.separable_set(p, [lambda n: n] * p, q), total)
    np.testing.assert_array_equal(index_sets.hyperbolic(p, q, 1.0), total)
    rows = {tuple(r) for r in total.tolist()}
    for idx in (index_sets.anisotropic(p, q, weights[:p]), index_sets.hyperbolic(p, q, s)):
        assert index_sets.is_downward_closed(idx) and idx[0].sum() == 0
        assert {tuple(r) for r in idx.tolist()} <= rows
        np.testing.assert_array_equal(index_sets.canonical_order(idx[::-1]), idx)
        # every axis keeps the degree its weight allows
    w = index_sets.normalised_weights(weights[:p])
    aniso = index_sets.anisotropic(p, q, weights[:p])
    for d in range(p):
        assert aniso[:, d].max() == int(np.floor(q / w[d] + 1e-12))


def test_the_definitions_on_small_cases():
    assert index_sets.anisotropic(2, 4, [1, 2]).tolist() == \
        [[0, 0], [1, 0], [0, 1], [2, 0], [1, 1], [0, 2], [3, 0], [2, 1], [4, 0]]
    assert index_sets.hyperbolic(2, 4, 0.5).tolist() == \
        [[0, 0], [1, 0], [0, 1], [2, 0], [1, 1], [0, 2], [3, 0], [0, 3], [4, 0], [0, 4]]
    assert not index_sets.is_downward_closed(np.array([[0, 0], [0, 2]]))
    with pytest.raises(ValueError):
        index_sets.hyperbolic(2, 3, 1.5)
    with pytest.raises(ValueError):
        index_sets.anisotropic(2, 3, [1.0, -1.0])


def brute_force_basis(basis, nodes):
    """Φ_α at (Q, p) nodes, straight from each germ's recurrence."""
    out = np.ones((nodes.shape[0], basis.size))
    for d, g in enumerate(basis.germs):
        table = g.evaluate(nodes[:, d], int(basis.degree[d]))
        out *= table[:, basis.indices[:, d]]
    return out


@pytest.mark.parametrize("make", [lambda: index_sets.hyperbolic(3, 4, 0.6),
                                  lambda: index_sets.anisotropic(3, 4, [1.0, 1.5, 2.5]),
                                  lambda: index_sets.enrich(multi_indices(3, 1), np.array([0, 1, 0, 0.5]), 0.4, 4)[0]])
def test_galerkin_tensors_of_any_downward_closed_set_match_brute_force_quadrature(make):
    """Triple products, couplings E[a Φ_i Φ_j] and E[ξ Φ_i Φ_j] on a non-total set, against a full
    tensor Gauss rule of the three germs (exact for these degrees) summed directly."""
    indices = make()
    assert index_sets.is_downward_closed(indices)
    germs = [standard_normal_germ("a"),
             askey_germ("b", make_distribution("b", {"dist": "Uniform", "lower": 0.0, "upper": 2.0}),
                        {"lower": 0.0, "upper": 2.0}),
             askey_germ("c", make_distribution("c", {"dist": "Beta", "alpha": 2.0, "beta": 3.0}),
                        {"alpha": 2.0, "beta": 3.0})]
    basis = PolynomialBasis(germs, indices)
    nodes, weights = tensor_grid([g.gauss(12) for g in germs])
    phi = brute_force_basis(basis, nodes)
    np.testing.assert_allclose(phi.T @ (weights[:, None] * phi), np.eye(basis.size), atol=1e-12)
    full = np.einsum("q,qi,qj,qk->ijk", weights, phi, phi, phi)
    i, j, k, v = basis.triple_tensor()
    mine = np.zeros_like(full)
    mine[i, j, k] = v
    np.testing.assert_allclose(mine, full, atol=1e-12)
    a = 1.0 + nodes[:, 0] ** 2 + 0.5 * nodes[:, 1]                # degree 2 in germ a, 1 in germ b
    expected = phi.T @ ((weights * a)[:, None] * phi)
    got = basis.coupling_matrix(lambda g: 1.0 + g["a"] ** 2 + 0.5 * g["b"], [0, 1], physical=False)
    np.testing.assert_allclose(got, expected, atol=1e-12)
    np.testing.assert_allclose(basis.linear_coupling(2).toarray(), phi.T @ ((weights * nodes[:, 2])[:, None] * phi),
                               atol=1e-12)


def test_enrichment_adds_only_what_keeps_the_set_downward_closed():
    start = multi_indices(2, 1)                                  # 00, 10, 01
    grown, added = index_sets.enrich(start, np.array([0.0, 0.9, 1e-6]), 1e-3, order=5)
    assert set(added) == {(2, 0), (1, 1)}         # the neighbours of (1, 0); (0, 1) is below the tolerance
    assert index_sets.is_downward_closed(grown)
    grown, added = index_sets.enrich(start, np.array([0.0, 0.9, 0.5]), 1e-3, order=5, caps=[5, 0])
    assert (0, 2) not in added and (1, 1) not in added and (2, 0) in added
    same, none = index_sets.enrich(start, np.array([0.0, 0.5, 0.5]), 1e-3, order=1)
    assert none == [] and np.array_equal(same, start)


def test_variance_shares():
    c = np.zeros((2, 3, 3))                     # (F = 2, N = 3, P = 3)
    c[0, :, 1] = 1.0
    c[1, :, 2] = 2.0
    c[1, :, 1] = 1.0
    shares = index_sets.variance_shares(c)
    assert shares[0] == 0 and shares[1] == pytest.approx(1.0) and shares[2] == pytest.approx(0.8)


# ----------------------------------------------------------------------------------- scenes
@pytest.mark.parametrize("over, message", [
    ({"stochastic.index_set": "sparse"}, "allowed: total, anisotropic, hyperbolic, adaptive"),
    ({"stochastic.index_set": "anisotropic", "stochastic.weights.d": 2.0}, "stochastic.weights.d: no input"),
    ({"stochastic.index_set": "anisotropic", "stochastic.weights.c": -1.0}, "expected a positive number"),
    ({"stochastic.weights.c": 2.0}, "only used by stochastic.index_set = 'anisotropic'"),
    ({"stochastic.index_set": "hyperbolic", "stochastic.q_norm": 0.0}, "stochastic.q_norm"),
    ({"stochastic.q_norm": 0.7}, "stochastic.q_norm: only used by stochastic.index_set = 'hyperbolic'"),
    ({"stochastic.index_set": "adaptive", "stochastic.q_norm": 0.7}, "the scene has 'adaptive'"),
    ({"stochastic.index_set": "adaptive", "stochastic.adaptive.tolerance": 2.0}, "stochastic.adaptive.tolerance"),
    ({"stochastic.adaptive.start": 0}, "stochastic.adaptive.start"),
    ({"stochastic.index_set": "adaptive", "stochastic.adaptive.pilot": [32, 32]},
     "stochastic.adaptive.pilot has 2 entries for a 1-D domain"),
    ({"stochastic.index_set": "adaptive", "stochastic.adaptive.pilot": [1]}, "needs ≥ 2 particles per axis"),
])
def test_scene_keys_are_checked(over, message):
    with pytest.raises(SceneError, match=message.replace("(", r"\(").replace(")", r"\)")):
        ssph_core.load_scene("advection-random-ic", over)


def test_hyperbolic_default_q_norm_is_recorded_and_survives_revalidation(small):
    scene = small("advection-random-ic", stochastic__order=4, **{"stochastic.index_set": "hyperbolic"})
    assert scene.data["stochastic"]["q_norm"] is None              # not given: the default, resolved where used
    again = ssph_core.scene.loading.validate(scene.data, "again")   # a validated scene's data validates again
    assert again.data["stochastic"]["q_norm"] is None
    sol = ssph_core.solve(scene)
    assert sol.meta["index_set"] == {"kind": "hyperbolic", "q_norm": 0.5}
    idx = np.asarray(sol.meta["multi_indices"])
    s = 0.5
    assert np.all(np.sum(idx.astype(float) ** s, axis=1) ** (1 / s) <= 4 + 1e-9)
    assert (2, 2, 0) not in {tuple(r) for r in idx}                # (2^.5 + 2^.5)^2 = 8 > 4: cut by the cross


def test_anisotropic_weights_shape_the_basis_and_are_recorded(small):
    scene = small("advection-random-ic", stochastic__order=4, **{"stochastic.index_set": "anisotropic",
                                                                 "stochastic.weights": {"beta": 4.0}})
    sol = ssph_core.solve(scene)
    idx = np.asarray(sol.meta["multi_indices"])
    assert idx[:, 2].max() == 1 and idx[:, 0].max() == 4           # beta: degree ≤ 4 / 4
    assert sol.meta["index_set"] == {"kind": "anisotropic", "weights": {"c": 1.0, "alpha": 1.0, "beta": 4.0}}
    e = ssph_core.errors(sol, ssph_core.exact(scene, last_only=True))
    assert e["mean"] < 1e-3 and e["std"] < 2e-2


def test_field_weights_follow_the_kl_eigenvalues(small):
    scene = small("advection-random-field", stochastic__order=3, **{"stochastic.index_set": "anisotropic"})
    from ssph_core.engine.problem import Problem
    problem = Problem(scene)
    lam = problem.operators.kl_expansion("u0").eigenvalues
    w = problem.germ_weights()
    np.testing.assert_allclose(w[1:], np.sqrt(lam[0] / lam))
    assert w[0] == 1.0
    listed = small("advection-random-field", **{"stochastic.index_set": "anisotropic",
                                                "stochastic.weights.u0": [1, 2, 3]})
    with pytest.raises(SceneError, match="3 weights for the field's 5 KL modes"):
        Problem(listed).germ_weights()


def test_adaptive_set_converges_and_says_why(small):
    scene = small("advection-random-ic", stochastic__order=5, **{"stochastic.index_set": "adaptive",
                                                                 "stochastic.adaptive.tolerance": 1e-4})
    sol = ssph_core.solve(scene)
    record = sol.meta["index_set"]
    assert record["kind"] == "adaptive" and record["why"].startswith("converged")
    sizes = [p["basis_size"] for p in record["passes"]]
    assert sizes[0] == 4 and sizes == sorted(sizes) and record["basis_size"] == sizes[-1] == sol.coeffs.shape[-1]
    assert record["passes"][-1]["would_add"] == 0 and set(record["passes"][0]["germ_total_share"]) == {"c", "alpha", "beta"}
    idx = np.asarray(sol.meta["multi_indices"])
    assert index_sets.is_downward_closed(idx) and len(idx) < 56       # fewer terms than total degree 5
    full = ssph_core.solve(small("advection-random-ic", stochastic__order=5))
    ref = ssph_core.exact(scene, last_only=True)
    e_adapt, e_full = ssph_core.errors(sol, ref), ssph_core.errors(full, ref)
    assert e_adapt["std"] < 3 * e_full["std"] + 1e-4 and e_adapt["mean"] < 3 * e_full["mean"] + 1e-5
    # a Solution keeps working with the set it was run on
    assert set(sol.sobol_summary("total")) == {"c", "alpha", "beta"}


def test_adaptive_stops_after_its_passes(small):
    scene = small("advection-random-ic", stochastic__order=5, **{"stochastic.index_set": "adaptive",
                                                                 "stochastic.adaptive.tolerance": 1e-8,
                                                                 "stochastic.adaptive.passes": 1})
    sol = ssph_core.solve(scene)
    record = sol.meta["index_set"]
    assert record["why"].startswith("stopped after 1 enrichment passes")
    assert len(record["passes"]) == 2 and record["passes"][-1]["basis_size"] == sol.coeffs.shape[-1]
    assert sol.timings["adaptive_passes_s"] == pytest.approx(sum(p["solve_s"] for p in record["passes"]))


def test_a_pass_that_blows_up_returns_the_last_stable_one(small):
    scene = small("burgers1d-random-ic", particles__n=[128], **{
        "time.dt": 1e-3, "stochastic.order": 9, "stochastic.index_set": "adaptive",
        "stochastic.basis": "askey",          # Hermite germs: the high orders blow up through the shocks
        "stochastic.adaptive.tolerance": 1e-9, "stochastic.adaptive.start": 5, "stochastic.adaptive.passes": 4})
    sol = ssph_core.solve(scene)
    record = sol.meta["index_set"]
    assert "blew up" in record["why"] and "blew_up" in record["passes"][-1]
    assert sol.coeffs.shape[-1] == record["passes"][-2]["basis_size"] and np.all(np.isfinite(sol.coeffs))


def test_regression_records_the_set_it_fits(small):
    scene = small("advection-random-ic", stochastic__order=2, **{"stochastic.index_set": "adaptive"})
    reg = ssph_core.regression(scene)
    assert reg.meta["index_set"]["kind"] == "total" and reg.coeffs.shape[-1] == 10


def interrupt_in_march(monkeypatch, scene, folder, march: int, step: int = 11, every: int = 5) -> None:
    """Run ``scene`` with checkpoints every ``every`` steps until a Ctrl-C after ``step`` of its ``march``-th march."""
    from ssph_core.engine import integrate
    original, marches = integrate._march, []

    def counted(*args, **kw):
        marches.append(1)
        checkpoint = args[12]

        def offer(n, u, out):
            checkpoint(n, u, out)
            if len(marches) == march and n == step:
                raise KeyboardInterrupt
        return original(*args[:12], offer, *args[13:], **kw)
    monkeypatch.setattr(integrate, "_march", counted)
    with pytest.raises(ssph_core.Interrupted):
        ssph_core.solve(scene, checkpoint_dir=folder, checkpoint_steps=every)
    monkeypatch.undo()


def resume_recording_runs(monkeypatch, scene, folder, every: int = 5):
    """``scene`` resumed from ``folder``, and the ``resume`` flag of every Galerkin run it made, in order."""
    from ssph_core.methods import solvers
    runs, real_run = [], solvers._galerkin_run
    monkeypatch.setattr(solvers, "_galerkin_run", lambda *a, **k: runs.append(a[7]) or real_run(*a, **k))
    return ssph_core.solve(scene, checkpoint_dir=folder, checkpoint_steps=every, resume=True), runs


def test_an_interrupted_adaptive_run_resumes_in_its_running_pass(small, tmp_path, monkeypatch):
    """Each pass checkpoints in DIR/adaptive/pass-K; a resume does not run the finished passes again, continues
    the interrupted one from its checkpoint, and gives the uninterrupted result bit for bit."""
    scene = small("advection-random-ic", stochastic__order=5, time__t_end=0.05,
                  **{"stochastic.index_set": "adaptive", "stochastic.adaptive.tolerance": 1e-4})
    whole = ssph_core.solve(scene)
    assert len(whole.meta["index_set"]["passes"]) >= 3
    interrupt_in_march(monkeypatch, scene, tmp_path, march=3)     # Ctrl-C after step 11 of the third pass
    assert (tmp_path / "adaptive" / "pass-2" / "checkpoint.npz").is_file()
    assert (tmp_path / "adaptive" / "pass-1" / "solution.npz").is_file()
    resumed, runs = resume_recording_runs(monkeypatch, scene, tmp_path)
    assert runs[0] is True and len(runs) == len(whole.meta["index_set"]["passes"]) - 2   # from pass 2 on only
    np.testing.assert_array_equal(resumed.coeffs, whole.coeffs)
    assert [p["basis_size"] for p in resumed.meta["index_set"]["passes"]] == \
        [p["basis_size"] for p in whole.meta["index_set"]["passes"]]
    assert resumed.meta["index_set"]["why"] == whole.meta["index_set"]["why"]
    other = scene.with_overrides({"parameters.c": 0.2})
    with pytest.raises(ssph_core.SSPHError, match="adaptive passes of a different scene"):
        ssph_core.solve(other, checkpoint_dir=tmp_path, resume=True)


def test_a_pilot_chooses_the_set_on_coarse_particles_and_the_set_runs_once_at_the_scene_s(small):
    """The passes at stochastic.adaptive.pilot particles, then the chosen set once at particles.n: the same set as
    passes at full resolution here, the result on the scene's particles, its cost the pilots' and the run's."""
    over = {"stochastic.index_set": "adaptive", "stochastic.adaptive.tolerance": 1e-4}
    full = ssph_core.solve(small("advection-random-ic", stochastic__order=5, **over))
    piloted = ssph_core.solve(small("advection-random-ic", stochastic__order=5,
                                    **dict(over, **{"stochastic.adaptive.pilot": [32]})))
    record = piloted.meta["index_set"]
    assert record["pilot"] == [32] and record["final"]["particles"] == [128]
    assert piloted.coeffs.shape[1] == 128 and piloted.x.shape == full.x.shape
    assert {tuple(r) for r in piloted.meta["multi_indices"]} == {tuple(r) for r in full.meta["multi_indices"]}
    assert [p["basis_size"] for p in record["passes"]] == [p["basis_size"] for p in full.meta["index_set"]["passes"]]
    np.testing.assert_allclose(piloted.coeffs, full.coeffs, rtol=0, atol=1e-12)     # the same set's run
    assert piloted.timings["solve_s"] == pytest.approx(piloted.timings["adaptive_passes_s"] + record["final"]["solve_s"])
    assert record["result_solve_s"] == pytest.approx(record["final"]["solve_s"])
    # without a pilot the result's cost is every pass's too, and the result run's own is kept
    assert full.timings["solve_s"] == pytest.approx(full.timings["adaptive_passes_s"])
    assert full.meta["index_set"]["result_solve_s"] == pytest.approx(full.meta["index_set"]["passes"][-1]["solve_s"])


def _cloud(tmp_path):
    """A particle file of 64 points on [0, 1]."""
    cloud = tmp_path / "cloud.csv"
    x = (np.arange(64) + 0.5) / 64
    np.savetxt(cloud, np.c_[x, np.full(64, 1 / 64)], delimiter=",", header="x,volume", comments="")
    return cloud


def test_a_pilot_is_refused_with_particles_from_a_file(tmp_path):
    cloud = _cloud(tmp_path)
    with pytest.raises(SceneError, match="particles come from particles.file"):
        ssph_core.load_scene("advection-random-ic", {"particles.file": str(cloud), "stochastic.index_set": "adaptive",
                                                     "stochastic.adaptive.pilot": [32]})


def test_a_piloted_run_interrupted_in_its_final_run_resumes_there(small, tmp_path, monkeypatch):
    scene = small("advection-random-ic", stochastic__order=5, time__t_end=0.05,
                  **{"stochastic.index_set": "adaptive", "stochastic.adaptive.tolerance": 1e-4,
                     "stochastic.adaptive.pilot": [32]})
    whole = ssph_core.solve(scene)
    n_passes = len(whole.meta["index_set"]["passes"])
    interrupt_in_march(monkeypatch, scene, tmp_path, march=n_passes + 1)   # in the final run, after every pass
    assert (tmp_path / "adaptive" / "final" / "checkpoint.npz").is_file()
    resumed, runs = resume_recording_runs(monkeypatch, scene, tmp_path)
    assert runs == [True]                        # no pass again; the final run from its checkpoint
    np.testing.assert_array_equal(resumed.coeffs, whole.coeffs)
    assert resumed.meta["index_set"]["final"]["basis_size"] == whole.meta["index_set"]["final"]["basis_size"]


def test_pruning_keeps_the_terms_at_the_tolerance_and_their_backward_neighbours():
    full = multi_indices(2, 3)                                  # (0,0) (1,0) (0,1) (2,0) (1,1) (0,2) (3,0) ...
    shares = np.zeros(len(full))
    rows = [tuple(r) for r in full.tolist()]
    shares[rows.index((1, 2))] = 1e-3                            # a degree-3 term whose ancestors hold nothing
    shares[rows.index((1, 0))] = 0.5
    shares[rows.index((3, 0))] = 1e-7                            # below the tolerance
    kept, dropped = index_sets.prune(full, shares, 1e-4)
    assert {tuple(r) for r in kept} == {(0, 0), (1, 0), (0, 1), (1, 1), (0, 2), (1, 2)}
    assert index_sets.is_downward_closed(kept) and len(kept) + len(dropped) == len(full)
    assert (3, 0) in dropped and (2, 0) in dropped
    only_mean, _ = index_sets.prune(full, np.zeros(len(full)), 1e-4)
    assert only_mean.tolist() == [[0, 0]]


def test_a_pruned_set_runs_its_pilot_pass_at_the_whole_degree_and_keeps_what_holds(small):
    """method 'prune': one pass of total degree q on the pilot, the kept terms (and their ancestors) once at
    the scene's particles; closer to total degree q than total degree q - 1 is, with fewer terms than q."""
    over = {"stochastic.index_set": "adaptive", "stochastic.adaptive.method": "prune",
            "stochastic.adaptive.tolerance": 1e-7, "stochastic.adaptive.pilot": [32]}
    scene = small("advection-random-ic", stochastic__order=6, **over)
    pruned = ssph_core.solve(scene)
    record = pruned.meta["index_set"]
    assert record["method"] == "prune" and len(record["passes"]) == 1
    total = {q: ssph_core.solve(small("advection-random-ic", stochastic__order=q)) for q in (5, 6)}
    full = total[6].coeffs.shape[-1]
    assert record["passes"][0]["basis_size"] == full                            # the pilot ran total degree 6
    kept = np.asarray(pruned.meta["multi_indices"])
    assert index_sets.is_downward_closed(kept) and record["passes"][0]["kept"] == len(kept) == record["basis_size"]
    assert record["final"]["particles"] == [128] and pruned.coeffs.shape[1] == 128
    assert record["why"].startswith(f"pruned: kept the {len(kept)} of the {full} terms")
    assert record["passes"][0]["largest_share_dropped"] < 1e-7
    assert len(kept) < full
    e_pruned = ssph_core.errors(pruned, total[6])
    e_lower = ssph_core.errors(total[5], total[6])
    assert e_pruned["std"] < e_lower["std"]
    assert pruned.timings["solve_s"] == pytest.approx(record["passes"][0]["solve_s"] + record["final"]["solve_s"])


def test_pruning_needs_a_pilot():
    with pytest.raises(SceneError, match="method = 'prune' needs stochastic.adaptive.pilot"):
        ssph_core.load_scene("advection-random-ic", {"stochastic.index_set": "adaptive",
                                                     "stochastic.adaptive.method": "prune"})
    with pytest.raises(SceneError, match="allowed: enrich, prune"):
        ssph_core.load_scene("advection-random-ic", {"stochastic.adaptive.method": "trim"})


def test_pruning_is_refused_with_particles_from_a_file(tmp_path):
    cloud = _cloud(tmp_path)
    with pytest.raises(SceneError, match="needs a pilot lattice, and the particles come from particles.file"):
        ssph_core.load_scene("advection-random-ic", {"particles.file": str(cloud), "stochastic.index_set": "adaptive",
                                                     "stochastic.adaptive.method": "prune"})
