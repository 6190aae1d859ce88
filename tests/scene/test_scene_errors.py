import subprocess
import sys

import pytest

import ssph_core
from ssph_core.cli.commands import main
from ssph_core.errors import SceneError

BAD = {
    "typo'd key": ({"time.dtt": 1e-3}, ["time.dtt", "did you mean 'dt'", "allowed"]),
    "unknown operator": ({"operator": "advecton"}, ["operator", "advection", "allowed"]),
    "negative smoothing length": ({"particles.h_factor": -1.2}, ["particles.h_factor", "positive"]),
    "unknown distribution": ({"stochastic.inputs.c.dist": "Gausian"}, ["stochastic.inputs.c.dist", "Normal",
                                                                      "allowed"]),
    "unsafe expression": ({"initial.u": "__import__('os').system('echo hi')"}, ["initial.u", "allowed"]),
    "wrong type": ({"stochastic.order": "five"}, ["stochastic.order", "integer"]),
    "unknown parameter": ({"parameters.speed": 1.0}, ["parameters.speed", "c"]),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_scenes_raise_scene_error_naming_the_key(case):
    overrides, words = BAD[case]
    with pytest.raises(SceneError) as info:
        ssph_core.load_scene("advection-gaussian", overrides=overrides)
    for w in words:
        assert w in str(info.value)


@pytest.mark.parametrize("case", sorted(BAD))
def test_cli_prints_one_clear_line_and_exits_nonzero(case, capsys):
    overrides, words = BAD[case]
    argv = ["run", "advection-gaussian", "--quiet"]
    for k, v in overrides.items():
        argv += ["--set", f"{k}={v!r}" if isinstance(v, str) else f"{k}={v}"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("ssph: error:") and "Traceback" not in err
    assert words[0] in err


def test_cli_subprocess_no_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\noperator = "advection"\n[domain]\nlower = [0.0]\nupper = [1.0]\n'
                   'periodic = [true]\n[particles]\nn = [32]\nh_factor = -1.0\n[time]\ndt = 0.01\nt_end = 0.1\n'
                   '[stochastic]\norder = 1\n[initial]\nu = "sin(2*pi*x)"\n[parameters]\nc = 1.0\n')
    proc = subprocess.run([sys.executable, "-m", "ssph_core.cli.commands", "run", str(bad)], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "particles.h_factor" in proc.stderr and "Traceback" not in proc.stderr


def test_junk_toml_and_unknown_scene():
    with pytest.raises(SceneError, match="built-in scenes"):
        ssph_core.load_scene("advection-gausian")


def test_overrides_are_dotted_keys():
    s = ssph_core.load_scene("advection-gaussian", overrides={"stochastic.order": 2, "time.dt": 5e-4})
    assert s.get("stochastic.order") == 2 and s.get("time.dt") == 5e-4


def test_a_resolved_scene_revalidates():
    s = ssph_core.load_scene("advection-random-field")
    again = s.with_overrides({"stochastic.fields.u0.modes": 7})
    assert again.get("stochastic.fields.u0.modes") == 7 and again.get("stochastic.fields.u0.energy") is None
