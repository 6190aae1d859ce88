"""Checkpoints checked before they are resumed (issue 17, item 5).

A damaged file, a step outside the run's grid or snapshots that step does
not imply is refused with one SSPHError naming the file; a killed writer's
temporaries are removed; editing a scene's prose keeps its checkpoint.
"""
import numpy as np
import pytest

import ssph_core
from ssph_core import SSPHError
from ssph_core.engine import integrate
from ssph_core.engine.checkpoint import FILE, PROSE_KEYS, Checkpoint, fingerprint

SMALL = {"particles.n": [32], "stochastic.order": 1, "time.t_end": 0.04, "time.snapshots": 21}
STOP = 17                     # the interrupted run's last step (of 40; snapshots every 2 steps)


def interrupted_run(monkeypatch, scene, folder, stop=STOP, every=5):
    """Run ``scene`` with checkpoints every ``every`` steps until a Ctrl-C after step ``stop``; the binding."""
    original, bound = integrate._march, {}

    def march(*args, **kw):
        checkpoint = args[12]

        def offer(n, u, out):
            checkpoint(n, u, out)
            if n == stop:
                raise KeyboardInterrupt
        return original(*args[:12], offer, *args[13:], **kw)
    bind = Checkpoint.bind

    def record(self, dt, n_steps, substeps):
        bound.update(dt=dt, n_steps=n_steps, substeps=substeps, basis_size=self.basis_size)
        return bind(self, dt, n_steps, substeps)
    monkeypatch.setattr(integrate, "_march", march)
    monkeypatch.setattr(Checkpoint, "bind", record)
    with pytest.raises(ssph_core.Interrupted):
        ssph_core.solve(scene, checkpoint_dir=folder, checkpoint_steps=every)
    monkeypatch.undo()
    return bound


@pytest.fixture
def genuine(tmp_path, monkeypatch):
    """(scene, folder, a bound Checkpoint) after a run interrupted at step 17."""
    scene = ssph_core.load_scene("burgers1d-random-ic", SMALL)
    bound = interrupted_run(monkeypatch, scene, tmp_path)
    ck = Checkpoint(tmp_path, scene.data, bound["basis_size"])
    ck.bind(bound["dt"], bound["n_steps"], bound["substeps"])
    return scene, tmp_path, ck


def refused(ck, match):
    with pytest.raises(SSPHError) as info:
        ck.load(ck.substeps)
    msg = str(info.value)
    assert str(ck.path) in msg and "delete it" in msg and "without --resume" in msg and "\n" not in msg, msg
    assert match in msg, msg
    return msg


def test_a_genuine_checkpoint_loads(genuine):
    _, _, ck = genuine
    step, state, stored = ck.load(ck.substeps)
    assert step == STOP and state.shape == (1, 32, ck.basis_size) and len(stored) == STOP // 2 + 1


def test_truncated_flipped_or_foreign_files_are_unreadable_in_one_line(genuine):
    _, _, ck = genuine
    raw = ck.path.read_bytes()
    damaged = [raw[:n] for n in range(0, len(raw), max(1, len(raw) // 40))] + [raw[:-1], b"not a zip at all"]
    for i in range(0, len(raw), max(1, len(raw) // 150)):
        for bit in (0x01, 0x80):
            flipped = bytearray(raw)
            flipped[i] ^= bit
            damaged.append(bytes(flipped))
    start = raw.find(b"state.npy")
    assert start > 0
    outcomes = set()
    for data in damaged:
        ck.path.write_bytes(data)
        try:
            step, _, _ = ck.load(ck.substeps)        # a flip in zip metadata no reader uses is harmless
            assert step == STOP
            outcomes.add("loaded")
        except SSPHError as exc:
            msg = str(exc)
            assert str(ck.path) in msg and "delete it" in msg and "\n" not in msg, msg
            outcomes.add(msg.split(" (")[0].split(":")[0])
    assert any("is unreadable" in o for o in outcomes)
    # a flip in an array's data (not its header): only the CRC tells, and it is checked
    flipped = bytearray(raw)
    flipped[start + 300] ^= 0x01
    ck.path.write_bytes(bytes(flipped))
    refused(ck, "is unreadable (")
    ck.path.write_bytes(raw[: len(raw) // 2])
    refused(ck, "is unreadable (")


@pytest.mark.parametrize("step, n_snapshots, match", [
    (1e9, 7, "step = 1000000000.0 is not an integer"),
    (10 ** 9, 28, "step = 1000000000 is outside [0, 40]"),
    (-5, 49, "step = -5 is outside [0, 40]"),
    (STOP, 7, "it holds 7 snapshots, but step 17 implies 9"),
    (40, 9, "it holds 9 snapshots, but step 40 implies 21"),
])
def test_a_hand_made_step_or_snapshot_count_is_refused(genuine, step, n_snapshots, match):
    scene, folder, ck = genuine
    with np.load(ck.path) as data:
        arrays = dict(data)
    arrays["step"] = np.asarray(step)
    snaps = arrays["snapshots"]
    arrays["snapshots"] = np.concatenate([snaps] * (n_snapshots // len(snaps) + 1))[:n_snapshots]
    np.savez(ck.path, **arrays)
    refused(ck, match)
    with pytest.raises(SSPHError, match="does not fit this run"):     # and through solve, before any step
        ssph_core.solve(scene, checkpoint_dir=folder, resume=True)


@pytest.mark.parametrize("splitting", ["none", "diffusion"])
def test_substepped_and_split_runs_resume_bit_identically(tmp_path, monkeypatch, splitting):
    """Substeps count as steps of the march unless Strang splitting substeps only the diffusion half."""
    scene = ssph_core.load_scene("burgers1d-random-ic", {"stochastic.order": 1, "parameters.nu_linear": 1.0,
                                                         "particles.n": [64], "time.t_end": 0.02,
                                                         "time.splitting": splitting})
    whole = ssph_core.solve(scene)
    k = whole.meta["time_stepping"].get("diffusion_substeps", whole.meta["time_stepping"]["substeps"])
    assert k > 1
    interrupted_run(monkeypatch, scene, tmp_path, stop=13, every=4)
    resumed = ssph_core.solve(scene, checkpoint_dir=tmp_path, resume=True)
    np.testing.assert_array_equal(resumed.coeffs, whole.coeffs)


def test_prose_keys_do_not_change_the_fingerprint(genuine):
    from ssph_core.scene.loading import SCHEMA
    assert set(PROSE_KEYS) == {"description", "readings"}
    assert all(SCHEMA[key].kind == "str" for key in PROSE_KEYS)
    scene, folder, _ = genuine
    prose = scene.with_overrides({"description": "another text", "readings": "another reading"})
    assert fingerprint(prose.data, 2, 1e-3, 40) == fingerprint(scene.data, 2, 1e-3, 40)
    for other in ({"name": "renamed"}, {"particles.n": [33]}, {"time.snapshots": 11}):
        assert fingerprint(scene.with_overrides(other).data, 2, 1e-3, 40) != fingerprint(scene.data, 2, 1e-3, 40)
    whole = ssph_core.solve(scene)
    resumed = ssph_core.solve(prose, checkpoint_dir=folder, resume=True)
    np.testing.assert_array_equal(resumed.coeffs, whole.coeffs)


def test_a_killed_writers_temporaries_are_removed_and_nothing_else(tmp_path):
    scene = ssph_core.load_scene("burgers1d-random-ic", SMALL)
    stale = [f".{FILE}.abc123.tmp", f".{FILE}.x.tmp", f".{FILE}..tmp"]
    kept = [f"{FILE}.abc.tmp", f".{FILE}.abc.tmp.keep", ".solution.npz.abc.tmp", "notes.tmp", FILE]
    for name in stale + kept:
        (tmp_path / name).write_bytes(b"partial")
    (tmp_path / f".{FILE}.dir.tmp").mkdir()
    Checkpoint(tmp_path, scene.data, 2)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(kept + [f".{FILE}.dir.tmp"])
    Checkpoint(tmp_path / "not-there-yet", scene.data, 2)          # no folder: nothing to clean
