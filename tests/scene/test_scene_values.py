"""Values a hostile probe tried (issue 17, items 7 and 8): each is refused by scene validation with a
SceneError naming the key, in one line, not a traceback from deep inside a run."""
import math

import pytest

import ssph_core
from ssph_core.cli.commands import main
from ssph_core.errors import SceneError
from ssph_core.scene.loading import MAX_STEPS, parse_value, spacing_limits, time_steps
from ssph_core.stochastic.basis import make_distribution

DEEP = "[" * 2000 + "]" * 2000

BAD = {
    "tiny dt": ({"time.dt": 1e-300}, ["time.dt", "steps exceed the limit"]),
    "infinite upper": ({"domain.upper": [math.inf]}, ["domain.upper", "finite"]),
    "nan lower": ({"domain.lower": [math.nan]}, ["domain.lower", "finite"]),
    "denormal spacing": ({"domain.upper": [1e-299]}, ["domain.upper[0]", "particle spacing", "rescale"]),
    "huge extent": ({"domain.upper": [1e300]}, ["domain.upper[0]", "particle spacing"]),
    "huge h_factor": ({"particles.h_factor": 1e200}, ["particles.h_factor", "smoothing length"]),
    "huge sigma": ({"stochastic.inputs.c.sigma": 1e300}, ["stochastic.inputs.c", "no finite mean and variance"]),
    "nested sigma": ({"stochastic.inputs.c.sigma": [[1]]}, ["stochastic.inputs.c.sigma", "a number"]),
    "string sigma": ({"stochastic.inputs.c.sigma": "big"}, ["stochastic.inputs.c.sigma", "a number"]),
    "nan mu": ({"stochastic.inputs.c.mu": math.nan}, ["stochastic.inputs.c.mu", "finite"]),
    "zero sigma": ({"stochastic.inputs.c.sigma": 0}, ["stochastic.inputs.c.sigma = 0", "must be > 0"]),
    "negative sigma": ({"stochastic.inputs.c.sigma": -0.1}, ["stochastic.inputs.c.sigma = -0.1", "must be > 0"]),
    "too many substeps": ({"time.substeps": 100_000_000}, ["time.substeps", "exceed the limit"]),
    "order beyond the limit": ({"stochastic.order": 2**63 - 1}, ["stochastic.order", "must be in 0"]),
    "deeply nested list": ({"particles.n": DEEP}, ["particles.n", "characters", "expected a non-empty list"]),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_values_raise_a_scene_error_naming_the_key(case):
    overrides, words = BAD[case]
    with pytest.raises(SceneError) as info:
        ssph_core.load_scene("advection-gaussian", overrides)
    text = str(info.value)
    assert "\n" not in text and len(text) < 400
    for w in words:
        assert w in text


@pytest.mark.parametrize("case", ["tiny dt", "denormal spacing", "zero sigma", "deeply nested list"])
def test_cli_prints_one_line_and_exits_2(case, capsys):
    argv = ["run", "advection-gaussian", "--quiet"]
    for k, v in BAD[case][0].items():
        argv += ["--set", f"{k}={v}"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("ssph: error:") and err.count("\n") == 1 and "Traceback" not in err
    assert BAD[case][1][0] in err


def test_more_snapshots_than_steps_store_one_per_step_and_say_so():
    """1,000 snapshots of 50 steps: 51 are stored, and the scene (meta.json) says 51, with a warning."""
    with pytest.warns(UserWarning, match=r"time.snapshots = 1000 exceeds the 50 steps .*: 51 snapshots"):
        scene = ssph_core.load_scene("advection-gaussian", {"time.snapshots": 1000, "time.t_end": 0.05,
                                                            "particles.n": [32], "stochastic.order": 1})
    assert scene.data["time"]["snapshots"] == 51
    sol = ssph_core.solve(scene)
    assert sol.t.shape == (51,) and sol.meta["scene"]["time"]["snapshots"] == 51


TABLES = {
    "Beta alpha = -1": ({"dist": "Beta", "alpha": -1, "beta": 1}, ["x.alpha = -1", "must be > 0"]),
    "Uniform(1, 0)": ({"dist": "Uniform", "lower": 1, "upper": 0}, ["x.lower = 1", "x.upper = 0"]),
    "Uniform(1, 1)": ({"dist": "Uniform", "lower": 1.0, "upper": 1.0}, ["x.lower", "less than"]),
    "Gamma shape 0": ({"dist": "Gamma", "shape": 0}, ["x.shape = 0", "must be > 0"]),
    "LogNormal sigma < 0": ({"dist": "LogNormal", "mu": 0, "sigma": -1}, ["x.sigma = -1"]),
    "LogNormal overflowing": ({"dist": "LogNormal", "mu": 0, "sigma": 30}, ["x:", "no finite mean and variance"]),
    "Student-t without moments": ({"dist": "StudentT", "df": 1}, ["x:", "not usable"]),
    "boolean parameter": ({"dist": "Normal", "mu": True}, ["x.mu = True", "a number"]),
    "infinite scale": ({"dist": "Normal", "sigma": math.inf}, ["x.sigma = inf", "finite"]),
}


@pytest.mark.parametrize("case", sorted(TABLES))
def test_distribution_parameters_are_checked(case):
    table, words = TABLES[case]
    with pytest.raises(SceneError) as info:
        make_distribution("x", table)
    for w in words:
        assert w in str(info.value)


@pytest.mark.parametrize("table", [{"dist": "Normal", "mu": 0.06, "sigma": 0.1}, {"dist": "Uniform"},
                                   {"dist": "LogNormal", "mu": -3.4779786904000076, "sigma": 1.5},
                                   {"dist": "Beta", "alpha": 2, "beta": 3}, {"dist": "Gamma", "shape": 2.0},
                                   {"dist": "TruncNormal", "lower": -math.inf, "upper": 1.0},
                                   {"dist": "Normal", "mu": 1e10, "sigma": 1e-3}])
def test_valid_distributions_still_pass(table):
    make_distribution("x", table)


def test_a_toml_file_nested_too_deeply_is_a_scene_error(tmp_path):
    path = tmp_path / "deep.toml"
    path.write_text(f'name = "deep"\noperator = "advection"\nv = {DEEP}\n', encoding="utf-8")
    with pytest.raises(SceneError, match="nested too deeply"):
        ssph_core.load_scene(str(path))
    assert parse_value(DEEP) == DEEP        # --set: the text itself, refused by its key in validation


def test_limits_at_their_edges_are_allowed():
    steps = time_steps(1e-3, 0.05)
    assert steps == 50
    ssph_core.load_scene("advection-gaussian", {"time.t_end": 0.05, "time.snapshots": steps + 1})
    ssph_core.load_scene("advection-gaussian", {"time.substeps": MAX_STEPS // 500})
    small, large = spacing_limits(1)
    assert (small, large) == (pytest.approx(1e-100), pytest.approx(1e100))
    ssph_core.load_scene("advection-gaussian", {"domain.upper": [1e-90], "particles.n": [64]})
    ssph_core.load_scene("advection-gaussian", {"stochastic.order": 1000})
