import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import ssph_core


def run_and_kill(args, out, wait_for):
    proc = subprocess.Popen([sys.executable, "-m", "ssph_core.cli.commands", *args, "--quiet", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(wait_for)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    return proc.returncode, err


@pytest.mark.parametrize("cmd", ["run", "mc"])
def test_sigterm_leaves_a_readable_partial_result(tmp_path, cmd):
    args = {"run": ["run", "advection-random-field", "--set", "time.t_end=20", "--set", "time.snapshots=2001"],
            "mc": ["mc", "advection-gaussian", "--samples", "200000", "--batch", "100"]}[cmd]
    code, err = run_and_kill(args, tmp_path / "o", wait_for=6.0)
    assert code == 130, err
    assert "partial" in err and "Traceback" not in err
    sol = ssph_core.Solution.load(tmp_path / "o")
    meta = json.loads((tmp_path / "o" / "meta.json").read_text())
    assert "partial" in meta
    assert np.all(np.isfinite(sol.mean)) and sol.mean.shape[0] == sol.t.shape[0] >= 1
    assert not list((tmp_path / "o").glob(".*"))            # no temporary files left behind
    if cmd == "mc":
        assert 2 <= meta["samples_completed"] < 200000


def test_keyboard_interrupt_in_the_library_carries_the_partial_solution():
    from ssph_core import hookimpl
    from ssph_core.engine.integrate import heun
    calls = {"n": 0}

    def interrupting(rhs, t, u, dt):          # a user pressing Ctrl-C during step 200
        calls["n"] += 1
        if calls["n"] == 200:
            raise KeyboardInterrupt
        return heun(rhs, t, u, dt)
    mod = type("m", (), {"ssph_integrators": staticmethod(hookimpl(lambda: {"interrupting": interrupting}))})
    with ssph_core.contract.registry.activate(mod):
        scene = ssph_core.load_scene("advection-gaussian", {"particles.n": [64], "stochastic.order": 1,
                                                           "time.dt": 1e-3, "time.snapshots": 5,
                                                           "time.integrator": "interrupting"})
        with pytest.raises(ssph_core.Interrupted) as info:
            ssph_core.solve(scene)
    part = info.value.partial
    assert part is not None and part.meta["partial"]["snapshots_completed"] == part.t.size == 2
    assert part.t[-1] == pytest.approx(0.125)
