"""The validation scripts under docs/validation whose figures the docs quote run (smoke tests at a small size).

Only the scripts and subcommands added with the evidence they print are run here; each is given a small
reference so that a change of the engine that breaks them shows up in the default run, not when a figure
is next measured.
"""
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = ROOT / "docs" / "validation"


def run(*args) -> str:
    done = subprocess.run([sys.executable, *map(str, args)], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """A Monte Carlo reference of burgers1d-random-ic with 8 samples (the scripts' scene at its resolution)."""
    out = tmp_path_factory.mktemp("ref") / "ref"
    import ssph_core
    ssph_core.monte_carlo(ssph_core.load_scene("burgers1d-random-ic"), samples=8, seed=1).save(out)
    return out


@pytest.mark.parametrize("what, extra, pattern", [
    ("clip", [], r"q= 1 node values clipped \(tolerance 0\.3\): solve +[\d.]+ s  mean [\d.e+-]+  std [\d.e+-]+"),
    ("closure", [], r"q= 1 bounded-entropy closure \(tolerance 0\.2\): solve +[\d.]+ s  mean [\d.e+-]+  std "
                    r"[\d.e+-]+  Newton steps per closure [\d.]+"),
    ("elements", ["--split", "2x1"], r"q= 1 2x1 elements: solves +[\d.]+ s \(all elements, [\d.]+ s with setup\)  "
                                     r"mean [\d.e+-]+  std [\d.e+-]+"),
], ids=["clip", "closure", "elements"])
def test_shock_remedies_subcommands_run(reference, what, extra, pattern):
    out = run(SCRIPTS / "shock_remedies.py", what, reference, "--orders", "1", *extra)
    assert re.search(pattern, out), out


def test_product_ceiling_prints_the_three_rates():
    out = run(SCRIPTS / "product_ceiling.py", "--repeat", "1")
    rates = [float(x) for x in re.findall(r"([\d.]+) G", out)]
    assert len(rates) == 3 and all(r > 0 for r in rates), out
    assert "% of the loop's" in out


def test_kernel_pair_prints_both_forms_solve_times():
    """docs/validation/kernel_pair.py (docs/results.md): needs the first form's commit in this checkout's history."""
    have = subprocess.run(["git", "-C", str(ROOT), "cat-file", "-e", "1b988d4^{commit}"], capture_output=True)
    if have.returncode != 0:
        pytest.skip("commit 1b988d4 (the first-form kernels) is not in this checkout's history")
    out = run(SCRIPTS / "kernel_pair.py", "burgers2d-random-viscosity", "--repeat", "1",
              "--set", "particles.n=[16,16]", "--set", "time.t_end=0.02")
    assert re.search(r"burgers2d-random-viscosity \(256 particles\): first-form kernels solve [\d.]+ s, lanes kernels "
                     r"[\d.]+ s \(best of 1 each, alternated\): [\d.]+x", out), out


def test_shock_remedies_clip_on_the_far_tails_only(reference):
    out = run(SCRIPTS / "shock_remedies.py", "clip", reference, "--orders", "1", "--tolerance", "0", "--below", "1e-4")
    assert re.search(r"q= 1 node values clipped \(tolerance 0, nodes of weight < 0\.0001 only\): solve +[\d.]+ s  "
                     r"mean [\d.e+-]+  std [\d.e+-]+", out), out


def test_fused_pair_prints_both_forms_and_their_difference():
    """docs/validation/fused_pair.py (docs/results.md) at 64², where the fused kernel runs, for a few steps."""
    out = run(SCRIPTS / "fused_pair.py", "burgers2d-fourier-ic", "--n", "64", "--repeat", "1",
              "--set", "time.t_end=0.004", "--set", "time.snapshots=2")
    m = re.search(r"burgers2d-fourier-ic at 64², q = 3: separate kernels solve [\d.]+ s, derivatives fused into the "
                  r"product [\d.]+ s \(best of 1 each, alternated\): [\d.]+x; largest difference in mean or std "
                  r"([\d.e+-]+)", out)
    assert m and float(m.group(1)) < 1e-12, out


def test_bounded_germs_prints_both_bases_and_the_matched_order(reference):
    out = run(SCRIPTS / "bounded_germs.py", reference, "--orders", "1,2", "--samples", "20")
    for basis in ("askey", "uniform"):
        assert re.search(rf"{basis} +q= 2 P=  6 solve +[\d.]+ s  mean [\d.e+-]+  std [\d.e+-]+", out), out
        assert re.search(rf"{basis} *: (cheapest order no worse|no order no worse)", out), out
    assert re.search(r"Monte Carlo 20 \(seed 0\): solve [\d.]+ s  realised mean", out), out


def test_entropy_configs_prints_sssph_and_monte_carlo_rows():
    out = run(SCRIPTS / "entropy_configs.py", "--particles", "512", "--orders", "1", "--seeds", "0", "--samples", "20",
              "--points", "6")
    assert re.search(r"S-SPH J=  512 q= 1: solve +[\d.]+ s  against the entropy solution: mean [\d.e+-]+  std "
                     r"[\d.e+-]+  \(ceiling against MC-20 at J = 512: \d+x\)", out), out
    assert re.search(r"the default rule \(the operator's points\) against 6² nodes: mean [\d.e+-]+", out), out
    assert re.search(r"MC-20 J=  512 seed 0: solve +[\d.]+ s  against the entropy solution: mean [\d.e+-]+", out), out


@pytest.fixture(scope="module")
def two_field_references(tmp_path_factory):
    """Two 8-sample Monte Carlo runs of burgers1d-random-field with different seeds."""
    import ssph_core
    scene = ssph_core.load_scene("burgers1d-random-field")
    paths = []
    for seed in (1, 2):
        out = tmp_path_factory.mktemp(f"field{seed}") / "ref"
        ssph_core.monte_carlo(scene, samples=8, seed=seed).save(out)
        paths.append(out)
    return paths


def test_two_references_prints_bands_pool_and_the_initial_data(two_field_references):
    out = run(SCRIPTS / "two_references.py", *two_field_references, "--orders", "1", "--collocation", "1")
    assert re.search(r"A against B: mean [\d.e+-]+  std [\d.e+-]+; expected from their bands", out), out
    assert re.search(r"pool \(16 samples\): band mean", out), out
    assert len(re.findall(r"pool: mean [\d.e+-]+ \([\d.]+ bands\)  std [\d.e+-]+ \([\d.]+ bands\)", out)) == 3, out
    assert "at t = 0 (the initial data" in out
    assert re.search(r"sparse grid level 1 \(\d+ nodes, the Monte Carlo samples' solver\) against S-SPH q = 1", out), out


def test_quadrature_reference_checks_itself_and_feeds_bounded_germs(reference, tmp_path):
    out = tmp_path / "col"
    text = run(SCRIPTS / "quadrature_reference.py", "--levels", "2,3", "--orders", "1", "--mc", reference,
               "--out", out)
    assert re.search(r"tensor Gauss level 3: 16 nodes, [\d.]+ s", text), text
    assert re.search(r"level 2 against level 3: at T mean [\d.e+-]+  std [\d.e+-]+;  at t = 0 mean", text), text
    assert re.search(r"Monte Carlo 8 \(seed 1\) against level 3: mean [\d.e+-]+ \([\d.]+ bands\)", text), text
    assert re.search(r"S-SPH q =  1 \(P =   3, solve [\d.]+ s\): at T mean", text), text
    text = run(SCRIPTS / "bounded_germs.py", out, "--orders", "1", "--bases", "uniform", "--samples", "20")
    assert "reference: tensor Gauss level 3 (16 nodes)" in text, text
    assert re.search(r"uniform +q= 1 P=  3 solve", text), text


def test_two_references_pools_like_the_concatenated_samples():
    import importlib.util
    import numpy as np
    import ssph_core
    spec = importlib.util.spec_from_file_location("two_references", SCRIPTS / "two_references.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    scene = ssph_core.load_scene("burgers1d-random-field", {"time.t_end": 0.05})
    a, b = (ssph_core.monte_carlo(scene, samples=8, seed=s, keep_samples=True) for s in (1, 2))
    pool = mod.pooled(a, b)
    both = np.concatenate([a.samples, b.samples])                  # (16, N, F) at the last snapshot
    np.testing.assert_allclose(pool.mean[-1], both.mean(axis=0), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(pool.std[-1], both.std(axis=0, ddof=1), rtol=1e-10, atol=1e-15)
    assert pool.meta["samples"] == 16
    with pytest.raises(SystemExit, match="hold 8 and 4 samples"):
        mod.pooled(a, ssph_core.monte_carlo(scene, samples=4, seed=3))


def test_peers_split_multiplies_back_to_the_ratio():
    """docs/validation/peers.py: each matched ratio printed as M/P x node/term cost, whose product is the ratio."""
    import importlib.util
    spec = importlib.util.spec_from_file_location("peers", SCRIPTS / "peers.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    row = ("S-SPH total q = 3", 1e-5, 1e-5, 6.33, 56)          # label, errors, solve s, P
    m = re.fullmatch(r" = M/P ([\d.]+) x node/term cost ([\d.]+)", mod.split(286, 38.84, row))
    assert m and float(m.group(1)) == pytest.approx(286 / 56, abs=0.05)
    assert float(m.group(1)) * float(m.group(2)) == pytest.approx(38.84 / 6.33, rel=0.02)


def test_pruned_sets_prints_every_set_against_the_reference():
    out = run(SCRIPTS / "pruned_sets.py", "--n", "6", "--pilot", "3", "--reference", "3", "--order", "3",
              "--tolerances", "1e-3", "--scenes", "burgers2d-fourier-ic")
    assert "burgers2d-fourier-ic at 6², t = 0.5; reference total degree 3 (P = 56" in out, out
    rows = re.findall(r"^(total q = 3|enriched 1e-3, q ≤ 3|pruned 0.001, q ≤ 3) +(\d+)  \[[\d, ]+\] +"
                      r"([\d.e+-]+) +([\d.e+-]+) +[\d.]+$", out, re.M)
    assert [r[0] for r in rows] == ["total q = 3", "enriched 1e-3, q ≤ 3", "pruned 0.001, q ≤ 3"], out
    assert float(rows[0][2]) == 0.0 and int(rows[2][1]) <= 56                   # total 3 is the reference itself
    out = run(SCRIPTS / "pruned_sets.py", "--n", "6", "--pilot", "3", "--order", "3", "--tolerances", "1e-3",
              "--scenes", "burgers2d-fourier-ic", "--paired", "1")
    assert re.fullmatch(r"burgers2d-fourier-ic at 6²: total q = 3 solve [\d.]+ s; pruned 0.001 \(P = \d+\) solve "
                        r"[\d.]+ s \(pilot [\d.]+ s \+ run [\d.]+ s\): [\d.]+ of total 3\n", out), out


@pytest.mark.slow
def test_peers_high_runs_every_method_at_degree_4():
    """docs/validation/peers.py --high on a tiny lattice (12², pilot 3²: the pilot needs a particle per KL mode):
    the degree-4 runs of every method are printed and matched."""
    out = run(SCRIPTS / "peers.py", "--n", "12", "--scenes", "burgers2d-random-viscosity", "--mc-samples", "20", "--high")
    assert "reference S-SPH total q = 5 (P = 252" in out, out
    for label in ("S-SPH total q = 4", "S-SPH adaptive 3e-4, q ≤ 4, 3²", "S-SPH pruned 1e-06, q ≤ 4, 3²",
                  "sparse grid level 4", "regression q = 4"):
        assert re.search(rf"^{re.escape(label)} +\d+ +[\d.e+-]+ +[\d.e+-]+ +[\d.]+$", out, re.M), (label, out)
    assert re.search(r"  sparse grid level 4: (matched by|no S-SPH run)", out), out


def test_band_check_prints_the_ratio_of_each_statistic(reference):
    out = run(SCRIPTS / "band_check.py", reference, "--runs", "2", "--samples", "4")
    assert re.search(r"burgers1d-random-ic: 2 Monte Carlo runs of 4 samples against monte-carlo", out), out
    assert len(re.findall(r"(mean|std) +at (T|t = 0) *: rms [\d.]+  median [\d.]+  largest [\d.]+", out)) == 4, out


def test_moving_runs_remeshed_2d_runs():
    out = run(SCRIPTS / "moving.py", "--only", "2d", "--n2d", "12", "--reference", "same", "--scene",
              "burgers2d-random-viscosity", "--shifting", "0", "--remesh", "4")
    assert re.search(r"moving, shifting 0, remesh 4: solve [\d.]+ s \([\d.]+x the fixed run\); finite: True; every "
                     r"particle inside the walls: True", out), out
    assert re.search(r"moving, shifting 0, remesh 4 +against 12² fixed: mean [\d.e+-]+, std [\d.e+-]+", out), out
