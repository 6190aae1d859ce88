"""`ssph stats`, `ssph plot --sobol / --pdf`, `ssph mc --keep-samples`: what each run answers, and says it cannot."""
import json

import numpy as np
import pytest

from ssph_core import Solution
from ssph_core.cli import main

SMALL = ["--set", "particles.n=[64]", "--set", "time.dt=2e-3", "--set", "stochastic.order=3"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("stats")
    assert main(["run", "advection-random-ic", "--quiet", "--out", str(base / "ssph"), *SMALL]) == 0
    assert main(["mc", "advection-random-ic", "--quiet", "--samples", "400", "--keep-samples",
                 "--out", str(base / "mc"), *SMALL]) == 0
    assert main(["mc", "advection-random-ic", "--quiet", "--samples", "20", "--out", str(base / "plain"),
                 *SMALL]) == 0
    return base


def test_stats_prints_the_sobol_table_and_quantiles(runs, capsys):
    assert main(["stats", str(runs / "ssph"), "--at", "x=0.25", "--at", "x=0.5", "--exceeds", "0.2"]) == 0
    out = capsys.readouterr().out
    assert "Sobol indices, variance-weighted over the 64 particles" in out
    for name in ("c", "alpha", "beta"):
        assert f"\n  {name} " in out
    assert "q=0.05" in out and "P(>0.2)" in out and "x=0.25" in out


def test_stats_json_matches_the_api(runs, capsys):
    assert main(["stats", str(runs / "ssph"), "--at", "x=0.25", "--json", "--q", "0.1", "0.9",
                 "--samples", "3000", "--seed", "4"]) == 0
    report = json.loads(capsys.readouterr().out)
    sol = Solution.load(runs / "ssph")
    first = sol.sobol_summary("first")
    row = {r["input"]: r for r in report["sobol"]}
    assert row["c"]["first"] == pytest.approx(first["c"][-1, 0], rel=1e-12)
    point = report["points"][0]
    q = sol.quantiles([0.1, 0.9], samples=3000, seed=4)
    assert point["quantiles"]["0.1"] == pytest.approx(q[0, point["particle"], 0], rel=1e-12)


def test_monte_carlo_runs_answer_what_they_can(runs, capsys):
    assert main(["stats", str(runs / "mc"), "--at", "x=0.5"]) == 0
    out = capsys.readouterr().out
    assert "a Monte Carlo run has none" in out and "400 kept Monte Carlo samples" in out
    assert main(["stats", str(runs / "plain"), "--at", "x=0.5"]) == 2
    err = capsys.readouterr().err
    assert "--keep-samples" in err and "Traceback" not in err
    assert main(["stats", str(runs / "plain")]) == 2
    assert "give --at POINT" in capsys.readouterr().err


@pytest.mark.parametrize("args, message", [
    (["--at", "x=0.25,x=0.3"], "expected coordinates"),
    (["--at", "q=1"], "expected coordinates"),
    (["--at", "x=abc"], "is not a number"),
    (["--q", "2"], "probabilities must be in"),
    (["--time", "7"], "outside the snapshots"),
])
def test_stats_refuses_bad_arguments(runs, capsys, args, message):
    assert main(["stats", str(runs / "ssph"), *args]) == 2
    assert message in capsys.readouterr().err


def test_plot_sobol_and_pdf_with_a_monte_carlo_histogram(runs, tmp_path, capsys):
    pytest.importorskip("matplotlib")
    assert main(["plot", str(runs / "ssph"), "--sobol", "--pdf", "x=0.25", "--mc", str(runs / "mc"),
                 "--out", str(tmp_path)]) == 0
    names = sorted(p.name for p in tmp_path.iterdir())
    assert "sobol_u.png" in names and any(n.startswith("pdf_u_x0.2") for n in names)
    assert main(["plot", str(runs / "ssph"), "--pdf", "x=0.25", "--mc", str(runs / "plain"),
                 "--out", str(tmp_path)]) == 2
    assert "kept no samples" in capsys.readouterr().err
    assert main(["plot", str(runs / "mc"), "--sobol", "--out", str(tmp_path)]) == 2
    assert "pick-freeze" in capsys.readouterr().err


def test_plot_sobol_maps_in_2d(tmp_path):
    pytest.importorskip("matplotlib")
    assert main(["run", "burgers2d-random-viscosity", "--quiet", "--out", str(tmp_path / "r"), "--set",
                 "particles.n=[8,8]", "--set", "stochastic.order=1", "--set", "time.t_end=0.02"]) == 0
    assert main(["plot", str(tmp_path / "r"), "--sobol", "--field", "u", "--out", str(tmp_path / "p")]) == 0
    assert sorted(p.name for p in (tmp_path / "p").iterdir()) == ["sobol_u.png", "sobol_u_germs.png"]


def test_kept_samples_match_the_saved_statistics(runs):
    mc = Solution.load(runs / "mc")
    assert mc.samples.shape == (400, 64, 1)
    np.testing.assert_allclose(mc.samples.mean(axis=0), mc.mean[-1], atol=1e-13)


def test_user_errors_in_stats_are_errors(runs, tmp_path, capsys):
    assert main(["stats", str(runs / "ssph"), "--at", "x=0.25", "--exceeds", "nan"]) == 2
    assert "threshold" in capsys.readouterr().err
    assert main(["run", "burgers2d-random-viscosity", "--quiet", "--out", str(tmp_path / "b"), "--set",
                 "particles.n=[8,8]", "--set", "stochastic.order=1", "--set", "time.t_end=0.02"]) == 0
    assert main(["stats", str(tmp_path / "b"), "--at", "x=0.25"]) == 2
    assert "give the coordinates x, y" in capsys.readouterr().err


def test_deterministic_and_unused_inputs_are_said(tmp_path, capsys):
    assert main(["run", "advection-random-ic", "--quiet", "--out", str(tmp_path / "d"), *SMALL, "--set",
                 "initial.u=sin(2*pi*x)", "--set", "parameters.c=0.06"]) == 0
    capsys.readouterr()
    assert main(["stats", str(tmp_path / "d"), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)                       # strict JSON: no NaN
    assert report["sobol"] == [] and any("deterministic" in n for n in report["notes"])
    assert any("does not depend on c, alpha, beta" in n for n in report["notes"])
    assert main(["run", "advection-random-ic", "--quiet", "--out", str(tmp_path / "o"), *SMALL, "--set",
                 "stochastic.order=0"]) == 0
    capsys.readouterr()
    assert main(["stats", str(tmp_path / "o"), "--json"]) == 0
    report = json.loads(capsys.readouterr().out, parse_constant=lambda c: pytest.fail(f"{c} in the JSON"))
    assert all(r["first"] is None for r in report["sobol"]) and any("no variance" in n for n in report["notes"])


def test_pdf_overlay_needs_samples_at_the_same_time(runs, tmp_path, capsys):
    pytest.importorskip("matplotlib")
    assert main(["plot", str(runs / "ssph"), "--pdf", "x=0.25", "--mc", str(runs / "mc"), "--times", "0.25",
                 "--out", str(tmp_path)]) == 2
    assert "its samples are at t = 0.5" in capsys.readouterr().err
    assert main(["plot", str(runs / "ssph"), "--pdf", "x=0.25", "--mc", str(runs / "ssph"),
                 "--out", str(tmp_path)]) == 2
    assert "not a Monte Carlo run" in capsys.readouterr().err
    assert main(["plot", str(runs / "ssph"), "--pdf", "x=0.25", "--times", "0.25", "--out", str(tmp_path)]) == 0
