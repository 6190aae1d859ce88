"""Output directories: checked before the run, never a partial run over a complete one, the solution kept
when the exact reference is interrupted, files under the user's umask."""
import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import time

import numpy as np
import pytest

import ssph_core
from ssph_core.cli.commands import main
from ssph_core.errors import SSPHError
from ssph_core.files import atomic_write, default_mode, prepare_dir, umask
from ssph_core.output.solution import Solution, holds_complete_run

TINY = ["--set", "particles.n=[64]", "--set", "time.t_end=0.05", "--set", "stochastic.order=2"]
CLI = [sys.executable, "-c", "import sys; from ssph_core.cli import main; sys.exit(main())"]


def tiny_solution(partial=False):
    x = np.linspace(0, 1, 4)[:, None]
    meta = {"partial": {"reason": "test"}} if partial else {}
    return Solution(x, np.array([0.0, 1.0]), np.zeros((2, 4, 1)), np.ones((2, 4, 1)), meta=meta)


def no_temporaries(folder):
    return not [p for p in folder.rglob(".*") if p.is_file()]


# ---- writable --out, checked before the run ----

@pytest.mark.parametrize("cmd", [["run", "advection-gaussian", "--quiet", *TINY],
                                 ["mc", "advection-gaussian", "--samples", "4", "--quiet"]])
@pytest.mark.parametrize("kind", ["file", "devnull", "under-a-file"])
def test_an_unwritable_out_is_refused_before_the_run(tmp_path, capsys, cmd, kind):
    (tmp_path / "afile").write_text("keep me")
    out = {"file": str(tmp_path / "afile"), "devnull": os.devnull, "under-a-file": str(tmp_path / "afile" / "x")}[kind]
    assert main([*cmd, "--out", out]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""                                 # nothing ran: no summary line
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"ssph: error: --out {out}: "), captured.err
    assert (tmp_path / "afile").read_text() == "keep me"


def read_only_prefix(tmp_path):
    """A command prefix under which ``tmp_path/ro`` is read-only (root ignores mode bits: drop the capability)."""
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    if os.geteuid() != 0:
        return ro, []
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        pytest.skip("running as root without setpriv: a read-only directory cannot be made")
    caps = "-dac_override,-dac_read_search"
    return ro, [setpriv, f"--inh-caps={caps}", f"--bounding-set={caps}"]


def test_a_read_only_out_is_refused_before_the_run(tmp_path):
    ro, prefix = read_only_prefix(tmp_path)
    for out in (ro, ro / "sub"):
        proc = subprocess.run([*prefix, *CLI, "run", "advection-gaussian", "--quiet", *TINY, "--out", str(out)],
                              capture_output=True, text=True)
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.startswith(f"ssph: error: --out {out}: ") and "Permission denied" in proc.stderr
        assert proc.stdout == "" and "Traceback" not in proc.stderr
    assert list(ro.iterdir()) == []
    ro.chmod(0o755)


def test_prepare_dir(tmp_path):
    deep = tmp_path / "a" / "b"
    assert prepare_dir(deep, "--out") == [deep, tmp_path / "a"] and deep.is_dir()
    assert prepare_dir(deep, "--out") == [] and list(deep.iterdir()) == []     # the probe file is gone
    with pytest.raises(SSPHError, match=r"^--out '': an empty path"):
        prepare_dir("", "--out")
    with pytest.raises(SSPHError, match="exists and is not a directory"):
        prepare_dir(os.devnull, "--out")


def test_out_made_for_a_failed_run_is_removed(tmp_path):
    out = tmp_path / "new" / "run"
    assert main(["run", "advection-lognormal-heavy", "--quiet", "--set", "time.integrator='heun'", "--set",
                 "particles.n=[128]", "--set", "time.dt=0.01", "--out", str(out)]) == 1     # unstable
    assert not (tmp_path / "new").exists()


# ---- a partial run never replaces a complete one ----

def test_solution_save_puts_a_partial_beside_a_complete_run(tmp_path):
    run = tmp_path / "run"
    assert tiny_solution(partial=True).save(run) == run                     # empty: the partial goes in
    assert not holds_complete_run(run)
    assert tiny_solution(partial=True).save(run) == run                     # a partial replaces a partial
    assert tiny_solution().save(run) == run and holds_complete_run(run)
    assert tiny_solution(partial=True).save(run) == tmp_path / "run.partial"
    assert holds_complete_run(run) and Solution.load(tmp_path / "run.partial").meta["partial"]


@pytest.fixture
def interrupting():
    """An integrator that raises KeyboardInterrupt at its 60th step, as Ctrl-C would."""
    from ssph_core import hookimpl
    from ssph_core.engine.integrate import heun
    calls = {"n": 0}

    def step(rhs, t, u, dt):
        calls["n"] += 1
        if calls["n"] == 60:
            raise KeyboardInterrupt
        return heun(rhs, t, u, dt)
    mod = type("m", (), {"ssph_integrators": staticmethod(hookimpl(lambda: {"interrupting": step}))})
    with ssph_core.contract.registry.activate(mod):
        yield ["--set", "time.integrator='interrupting'", "--set", "time.dt=1e-3", "--set", "time.snapshots=5"]


def test_an_interrupted_run_goes_beside_a_complete_one(tmp_path, capsys, interrupting):
    run = tmp_path / "run"
    sets = ["--set", "particles.n=[64]", "--set", "time.t_end=0.1", "--set", "stochastic.order=1"]
    assert main(["run", "advection-gaussian", "--quiet", *sets, "--out", str(run)]) == 0
    (run / "plots").mkdir()
    (run / "plots" / "u_profiles.png").write_bytes(b"old picture")
    before = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    capsys.readouterr()
    assert main(["run", "advection-gaussian", "--quiet", *sets, *interrupting, "--out", str(run)]) == 130
    err = capsys.readouterr().err
    assert f"wrote the completed part to {run}.partial" in err and "holds a complete run" in err
    assert {p.name: p.read_bytes() for p in run.iterdir() if p.is_file() and p.name != "checkpoint.npz"} == before
    assert (run / "plots" / "u_profiles.png").read_bytes() == b"old picture"
    part = Solution.load(tmp_path / "run.partial")
    assert part.meta["partial"] and part.t.size == 3 and no_temporaries(tmp_path)
    # resumed from DIR/checkpoint.npz, it completes in DIR; the stale DIR.partial goes, the old plots are pointed out
    assert (run / "checkpoint.npz").exists()
    assert main(["run", "advection-gaussian", "--quiet", *sets, *interrupting, "--out", str(run), "--resume"]) == 0
    out = capsys.readouterr().out
    assert not (tmp_path / "run.partial").exists() and f"removed {run}.partial" in out
    assert f"{run / 'plots'} may hold files of an earlier run" in out
    assert not (run / "checkpoint.npz").exists() and not Solution.load(run).partial


def test_an_interrupted_run_into_an_empty_directory_goes_there(tmp_path, capsys, interrupting):
    run = tmp_path / "run"
    sets = ["--set", "particles.n=[64]", "--set", "time.t_end=0.1", "--set", "stochastic.order=1"]
    assert main(["run", "advection-gaussian", "--quiet", *sets, *interrupting, "--out", str(run)]) == 130
    assert f"wrote the completed part to {run} (meta.json: partial)" in capsys.readouterr().err
    assert Solution.load(run).meta["partial"] and not (tmp_path / "run.partial").exists()


# ---- SIGTERM while the exact reference is computed keeps the finished solution ----

def test_sigterm_during_the_exact_reference_keeps_the_solution(tmp_path):
    """burgers1d-random-ic at order 1: a ~1 s solve, then ~6 s of Hopf–Lax reference (24² nodes)."""
    out = tmp_path / "o"
    proc = subprocess.Popen([*CLI, "run", "burgers1d-random-ic", "--set", "stochastic.order=1", "--quiet",
                             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not (out / "solution.npz").exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)                                      # well inside the reference
    proc.send_signal(signal.SIGTERM)
    stdout, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert err.strip() == (f"ssph: interrupted after the solve, while computing the exact reference; the solution "
                           f"is complete and written to {out}/solution.npz and {out}/meta.json; "
                           f"meta.json: reference not computed")
    assert f"wrote {out}/solution.npz" in stdout and "relative L2" not in stdout
    meta = json.loads((out / "meta.json").read_text())
    assert "partial" not in meta and meta["reference"]["status"] == "not computed"
    assert "interrupted" in meta["reference"]["reason"]
    t = meta["timings"]
    assert t["reference_s"] > 0.3 and t["total_s"] >= t["solve_s"]
    sol = Solution.load(out)
    assert sol.t[-1] == pytest.approx(0.5) and np.all(np.isfinite(sol.mean))
    assert sorted(p.name for p in out.iterdir()) == ["meta.json", "solution.npz"]      # no checkpoint, no temp


def test_a_finished_run_records_the_reference_and_its_time(tmp_path, capsys):
    assert main(["run", "advection-gaussian", "--quiet", *TINY, "--out", str(tmp_path / "o")]) == 0
    assert "(reference " in capsys.readouterr().out
    meta = json.loads((tmp_path / "o" / "meta.json").read_text())
    assert meta["reference"]["status"] == "computed" and meta["reference"]["error_mean"] < 1e-3
    assert meta["timings"]["reference_s"] > 0


# ---- file modes follow the umask ----

@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002])
def test_files_follow_the_umask(tmp_path, mask):
    old = os.umask(mask)
    try:
        assert umask() == mask and default_mode() == 0o666 & ~mask
        path = atomic_write(tmp_path / "f.txt", lambda f: f.write("x"))
        assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask
        tiny_solution().save(tmp_path / "run")
        assert {stat.S_IMODE(p.stat().st_mode) for p in (tmp_path / "run").iterdir()} == {0o666 & ~mask}
    finally:
        os.umask(old)
    assert stat.S_IMODE(atomic_write(tmp_path / "g", lambda f: f.write("x"), mode=0o600).stat().st_mode) == 0o600


def test_a_signal_during_the_write_waits_for_it(tmp_path, capsys, monkeypatch):
    """SIGTERM while solution.npz is written: the write finishes, then the run stops (130) with both files whole."""
    real_save = Solution.save

    def save_under_fire(self, path):
        os.kill(os.getpid(), signal.SIGTERM)             # held back until the write is done
        return real_save(self, path)
    monkeypatch.setattr(Solution, "save", save_under_fire)
    out = tmp_path / "o"
    assert main(["run", "advection-gaussian", "--quiet", *TINY, "--out", str(out)]) == 130
    err = capsys.readouterr().err
    assert "while writing the solution; the solution is complete and written to" in err
    assert Solution.load(out).t[-1] == pytest.approx(0.05) and no_temporaries(out)
