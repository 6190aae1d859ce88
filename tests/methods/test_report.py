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
                 "--set", "compare.reference_samples=60"]) == 0
    rows = list(csv.DictReader(open(tmp_path / "report.csv")))
    assert rows[0]["reference"].startswith("monte-carlo (60 samples, seed 1000000)")
    assert all(float(r["error_std"]) > 0 for r in rows)      # no run is the reference itself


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
