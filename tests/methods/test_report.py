import csv

import pytest

from ssph_core.cli.commands import main

TINY = ["--set", "particles.n=[32]", "--set", "time.dt=0.01", "--set", "time.t_end=0.2"]


def test_quick_report_writes_csv_markdown_and_png(tmp_path, capsys):
    assert main(["report", "advection-gaussian", "--quick", "--out", str(tmp_path), *TINY]) == 0
    rows = list(csv.DictReader(open(tmp_path / "report.csv")))
    methods = {r["method"] for r in rows}
    assert methods == {"s-sph", "collocation", "regression", "monte-carlo"} and rows[0]["reference"] == "exact"
    assert all(float(r["solve_s"]) > 0 and float(r["error_mean"]) >= 0 for r in rows)
    md = (tmp_path / "report.md").read_text()
    assert "Speed-up at matched accuracy" in md and "advection-gaussian" in md
    pytest.importorskip("matplotlib")
    assert (tmp_path / "error_vs_time.png").stat().st_size > 10_000


def test_report_takes_the_scenes_monte_carlo_reference(tmp_path):
    assert main(["report", "burgers1d-random-ic", "--quick", "--out", str(tmp_path), *TINY,
                 "--set", 'compare.reference="monte-carlo"', "--set", "compare.reference_samples=60"]) == 0
    rows = list(csv.DictReader(open(tmp_path / "report.csv")))
    assert rows[0]["reference"].startswith("monte-carlo (60 samples, seed 1000000)")
    assert all(float(r["error_std"]) > 0 for r in rows)      # no run is the reference itself


def test_report_takes_the_scenes_quadrature_reference(tmp_path):
    assert main(["report", "burgers1d-random-ic", "--quick", "--out", str(tmp_path), *TINY,
                 "--set", "compare.reference_level=8"]) == 0
    rows = list(csv.DictReader(open(tmp_path / "report.csv")))
    assert rows[0]["reference"] == ("tensor Gauss–Legendre quadrature on bounded germs (level 8, 81 runs) of the "
                                    "same discretisation")
    assert all(float(r["error_std"]) > 0 for r in rows)


def test_monte_carlo_and_collocation_report_their_kernel_warm_up_as_compile_time():
    import ssph_core
    scene = ssph_core.load_scene("advection-gaussian", {"particles.n": [32], "time.dt": 0.01, "time.t_end": 0.2})
    for sol in (ssph_core.monte_carlo(scene, samples=30, batch=10), ssph_core.collocation(scene, level=2)):
        t = sol.timings
        assert t["compile_s"] > 0
        assert t["setup_s"] + t["compile_s"] + t["solve_s"] <= t["total_s"] * (1 + 1e-9)


def test_a_sweep_over_particle_counts_measures_every_run_against_the_exact_solution(tmp_path):
    """Issue 20: `--particles` reruns every method at each count, dt scaled by the spacing."""
    assert main(["report", "burgers1d-random-ic", "--out", str(tmp_path), "--particles", "64,128",
                 "--orders", "1,2", "--levels", "1", "--samples", "20", "--seeds", "0,1",
                 "--set", "time.t_end=0.05"]) == 0
    rows = list(csv.DictReader(open(tmp_path / "report.csv")))
    assert {r["particles"] for r in rows} == {"64", "128"}
    assert all(r["reference"] == "exact (at each particle count)" for r in rows)
    dts = {r["particles"]: r["setting"].rsplit("dt ", 1)[1] for r in rows}
    assert float(dts["64"]) == pytest.approx(1e-3 * 512 / 64) and float(dts["128"]) == pytest.approx(1e-3 * 4)
    by = {(r["method"], r["setting"].split(",")[0], r["particles"]): r for r in rows}
    # the finer run is the more accurate one against the exact solution (first order in h through a shock)
    assert float(by["s-sph", "order 2", "128"]["error_mean"]) < float(by["s-sph", "order 2", "64"]["error_mean"])
    md = (tmp_path / "report.md").read_text()
    assert "20 (64 particles)" in md and "20 (128 particles)" in md


def test_a_run_that_blows_up_is_a_row_not_the_end_of_the_sweep(tmp_path):
    # dt = 0.02 at 16 particles: 0.32 spacings per unit speed a step, with |u| up to 0.7 through the shocks
    assert main(["report", "burgers1d-random-ic", "--out", str(tmp_path), "--particles", "16",
                 "--orders", "1", "--levels", "1", "--samples", "10", "--seeds", "0",
                 "--set", "time.dt=0.02", "--set", "time.t_end=2.0"]) == 0
    rows = list(csv.DictReader(open(tmp_path / "report.csv")))
    assert any(r["failed"] for r in rows), rows
    assert all(float(r["error_mean"]) == float("inf") for r in rows if r["failed"])


@pytest.mark.parametrize("args, message", [
    (["--particles", "512,1"], "--particles 512,1: must be particle counts of at least 2"),
    (["--particles", "512,512"], "each once"),
    (["--orders", "a"], "--orders a: must be integers"),
    (["--samples", "1"], "--samples 1: must be sample counts of at least 2"),
])
def test_report_sweep_options_refuse_bad_lists(tmp_path, capsys, args, message):
    assert main(["report", "burgers1d-random-ic", "--out", str(tmp_path / "r"), *args]) == 2
    assert message in capsys.readouterr().err


def test_failed_runs_are_never_a_match_and_a_failed_seed_fails_its_group():
    from ssph_core.methods.report import Row, matched_speedups
    inf = float("inf")
    rows = [Row("s", "s-sph", "order 1", 1e-1, 1e-1, 0, 0, 0.01, 0.01, {"particles": 64}),
            Row("s", "s-sph", "order 2", inf, inf, 0, 0, inf, inf, {"particles": 64, "failed": "blew up"}),
            Row("s", "monte-carlo", "10 samples, seed 0", inf, inf, 0, 0, inf, inf, {"particles": 64, "failed": "x"}),
            Row("s", "monte-carlo", "10 samples, seed 0", 1e-3, 1e-3, 0, 0, 1.0, 1.0, {"particles": 128}),
            Row("s", "monte-carlo", "10 samples, seed 1", 1e-3, 1e-3, 0, 0, 1.0, 1.0, {"particles": 128})]
    out = {m["particles"]: m for m in matched_speedups(rows)}
    assert out[64] == {"samples": 10, "particles": 64, "failed": "x"}
    assert out[128]["s-sph"] is None          # the failed order 2 (inf ≤ inf) is not a match


def test_a_failed_row_keeps_the_markdown_table_whole_and_many_counts_plot(tmp_path):
    assert main(["report", "burgers1d-random-ic", "--out", str(tmp_path), "--particles", "16,20,24,28,32,40",
                 "--orders", "1", "--levels", "1", "--samples", "10", "--seeds", "0",
                 "--set", "time.dt=0.02", "--set", "time.t_end=2.0"]) == 0
    md = (tmp_path / "report.md").read_text().splitlines()
    table = [line for line in md if line.startswith("| s-sph") or line.startswith("| monte-carlo")]
    assert table and all(line.replace("\\|", "").count("|") == 8 for line in table), table


def test_particle_sweeps_refuse_what_they_cannot_refine_before_any_run(tmp_path, capsys):
    import numpy as np
    np.savez(tmp_path / "cloud.npz", x=np.linspace(0.01, 0.99, 32)[:, None], volume=np.full(32, 1 / 32))
    assert main(["report", "heat-random-diffusivity", "--out", str(tmp_path / "a"), "--particles", "16,64",
                 "--set", f"particles.file='{tmp_path / 'cloud.npz'}'"]) == 2
    assert "particles.file" in capsys.readouterr().err
    assert main(["report", "burgers1d-random-ic", "burgers2d-fourier-ic", "--out", str(tmp_path / "b"),
                 "--particles", "16"]) == 2
    err = capsys.readouterr().err
    assert "--particles measures every run against the exact solution" in err and "burgers2d" in err
    assert not (tmp_path / "b" / "report.csv").exists()


def test_particle_counts_refine_every_axis_alike():
    from ssph_core.methods.report import at_resolution
    s = at_resolution("burgers2d-obstacle", {}, 40)
    assert s.data["particles"]["n"] == [40, 20] and s.data["time"]["dt"] == pytest.approx(1e-3 * 2)


def test_the_reference_seed_is_not_a_sweep_seed(tmp_path, capsys):
    assert main(["report", "burgers1d-random-ic", "--out", str(tmp_path), "--seeds", "0,1000000",
                 "--orders", "1", "--levels", "1", "--samples", "10", "--set", 'compare.reference="monte-carlo"']) == 2
    assert "seed of the scene's Monte Carlo reference" in capsys.readouterr().err
