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
