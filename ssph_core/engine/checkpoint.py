"""Checkpoints of long S-SPH runs, and resuming from them.

A checkpoint holds the state after step n, the snapshots stored so far and a
fingerprint of the resolved scene and basis.  It is written atomically (to a
temporary name, then renamed), at most every ``every_s`` seconds of wall
time (or every ``every_steps`` steps), so an interrupted run loses at most
that much work.  Resuming continues the same march from step n + 1 — same
steps, times and arithmetic — so the result equals the uninterrupted run's.

A checkpoint is checked before it is resumed: a file that cannot be read
(truncated, corrupted: every member's CRC is verified) or whose step and
snapshots do not fit the run's time grid is refused with one
:class:`~ssph_core.errors.SSPHError` that names the file and says to delete
it; temporaries left by a killed writer (``.checkpoint.npz.*.tmp``) are
removed when a :class:`Checkpoint` is created.
"""
from __future__ import annotations

import hashlib
import json
import os
import time
import zipfile
from pathlib import Path

import numpy as np

from ..errors import SSPHError
from ..files import atomic_write
from .integrate import time_grid

FILE = "checkpoint.npz"
#: The temporaries :func:`~ssph_core.files.atomic_write` writes beside ``checkpoint.npz`` (a kill -9 can leave one).
TEMPORARIES = f".{FILE}.*.tmp"

#: Scene keys of pure prose (``SCHEMA``'s free-text ``description`` and ``readings``): they change no result.
PROSE_KEYS = ("description", "readings")
#: Scene tables and keys that do not change a run's result.
RUN_NEUTRAL_KEYS = ("compare",) + PROSE_KEYS


def fingerprint(scene_data: dict, basis_size: int, dt: float | None = None, n_steps: int | None = None) -> str:
    """The resolved scene, the basis size and the step actually used (``time.dt = "auto"`` resolves per run).

    The ``compare`` table (what ``ssph compare`` measures against) and the
    prose keys ``description`` and ``readings`` do not change a run, so they
    are left out (:data:`RUN_NEUTRAL_KEYS`): editing them keeps checkpoints
    resumable.

    Parameters
    ----------
    scene_data : dict
        The resolved scene; its :data:`RUN_NEUTRAL_KEYS` are ignored.
    basis_size : int
        The number P of PC coefficients.
    dt, n_steps : float and int, optional
        The step actually used and the number of steps, once the run has resolved them.

    Returns
    -------
    str
        The SHA-256 hex digest of all four.
    """
    data = {k: v for k, v in scene_data.items() if k not in RUN_NEUTRAL_KEYS}
    text = json.dumps(data, sort_keys=True, default=str) + f"|P={basis_size}|dt={dt!r}|n={n_steps}"
    return hashlib.sha256(text.encode()).hexdigest()


class Checkpoint:
    """Periodic atomic checkpoints in ``folder/checkpoint.npz``.

    Creating one removes the temporaries (:data:`TEMPORARIES`) an earlier
    writer killed mid-write left in ``folder``.

    Parameters
    ----------
    folder : str or Path
        Where the checkpoint lives; created on the first write.
    scene_data : dict
        The resolved scene (see :func:`fingerprint`).
    basis_size : int
        P, the number of PC coefficients.
    every_s : float
        Seconds of wall time between writes.
    every_steps : int, optional
        Write every this many steps instead of by wall time.
    """

    def __init__(self, folder: str | Path, scene_data: dict, basis_size: int, every_s: float = 30.0,
                 every_steps: int | None = None):
        self.path = Path(folder) / FILE
        self.scene_data, self.basis_size = scene_data, basis_size
        self.key = fingerprint(scene_data, basis_size)
        self.every_s, self.every_steps = float(every_s), every_steps
        self.last = time.perf_counter()
        self.written = 0
        self.substeps = 1
        self.dt, self.n_steps = None, None
        self.extra: dict = {}          # arrays a run keeps beside its state (``extra_*`` in the file), as last loaded
        self._remove_temporaries()

    def _remove_temporaries(self) -> None:
        """Delete the stale ``.checkpoint.npz.*.tmp`` files beside the checkpoint (files of that pattern only)."""
        if not self.path.parent.is_dir():
            return
        for tmp in self.path.parent.glob(TEMPORARIES):
            try:
                if tmp.is_file() and not tmp.is_symlink():
                    tmp.unlink()
            except OSError:          # cleaning up is a courtesy: a temporary that cannot go stays
                pass

    def bind(self, dt: float, n_steps: int, substeps: int) -> None:
        """The run's resolved step, step count and substeps (part of the checkpoint's identity).

        Parameters
        ----------
        dt : float
            The step of one ``time.dt``.
        n_steps : int
            Steps of the run.
        substeps : int
            Substeps per step.
        """
        self.key = fingerprint(self.scene_data, self.basis_size, float(dt), int(n_steps))
        self.substeps = int(substeps)
        self.dt, self.n_steps = float(dt), int(n_steps)

    def load(self, substeps: int):
        """``(step, state, snapshots)`` from the checkpoint, or None if there is none.

        Parameters
        ----------
        substeps : int
            The run's substeps per step; they must match the checkpoint's.

        Returns
        -------
        tuple of (int, numpy.ndarray, list of numpy.ndarray) or None
            The last step written, the state after it and the snapshots stored up to it.

        Raises
        ------
        SSPHError
            When the file cannot be read as a checkpoint (truncated, corrupted, not an npz of the
            expected arrays), belongs to another scene, order or step, or holds a step outside
            ``[0, n_steps]`` or a number of snapshots that step does not imply.
        """
        if not self.path.exists():
            return None
        key, step, k, state, snaps = self._read()
        if key != self.key or k != substeps:
            raise SSPHError(f"{self.path}: the checkpoint belongs to a different scene, order or time step; "
                            f"delete it (or run without --resume) to start afresh")
        self._check(step, state, snaps)
        return int(step), state, list(snaps)

    def _read(self):
        """The checkpoint's arrays (key, step, substeps, state, snapshots), or one SSPHError saying it is unreadable."""
        try:
            with zipfile.ZipFile(self.path) as archive:
                bad = archive.testzip()          # every member read whole: np.load alone checks no CRC it stops short of
            if bad is not None:
                raise ValueError(f"member {bad} fails its CRC check")
            with np.load(self.path, allow_pickle=False) as data:
                self.extra = {k[len("extra_"):]: data[k] for k in data.files if k.startswith("extra_")}
                return (str(data["key"]), data["step"], int(data["substeps"]), data["state"],
                        data["snapshots"])
        # everything in the block parses the file; whatever a damaged or foreign file raises
        # (BadZipFile, EOFError, OSError, KeyError, ValueError, NotImplementedError, ...) means the same
        except Exception as exc:
            reason = " ".join(f"{type(exc).__name__}: {exc}".split())
            raise SSPHError(f"the checkpoint at {self.path} is unreadable ({reason}); delete it to start afresh, "
                            f"or run without --resume") from None

    def _check(self, step: np.ndarray, state: np.ndarray, snaps: np.ndarray) -> None:
        """Refuse a step outside the run's grid, or snapshots that step does not imply (SSPHError)."""
        def refuse(what):
            raise SSPHError(f"the checkpoint at {self.path} does not fit this run: {what}; delete it to start "
                            f"afresh, or run without --resume")
        if step.ndim != 0 or step.dtype.kind not in "iu":
            refuse(f"its step = {step.tolist()!r} is not an integer")
        step = int(step)
        if state.ndim != 3 or state.dtype.kind != "f" or state.shape[-1] != self.basis_size:
            refuse(f"its state has shape {state.shape} ({state.dtype}), not (fields, particles, {self.basis_size})")
        if snaps.dtype.kind != "f" or snaps.shape[1:] != state.shape:
            refuse(f"its snapshots have shape {snaps.shape}, not (snapshots,) + {state.shape}")
        if self.n_steps is None:          # not bound: no grid to check against
            return
        # steps per time.dt the march counts: the substeps, or 1 where a Strang-split step substeps only
        # its diffusion half (the checkpoint cannot tell which when splitting is asked for, so either fits)
        tim = self.scene_data["time"]
        marches = {self.substeps, 1} if tim["splitting"] == "diffusion" else {self.substeps}
        _, _, grid = time_grid(self.dt, tim["t_end"], tim["snapshots"])      # the snapshot steps, per time.dt
        implied = {k: int(np.count_nonzero(grid * k <= step)) for k in marches if 0 <= step <= self.n_steps * k}
        if not implied:
            refuse(f"its step = {step} is outside [0, {self.n_steps * max(marches)}], the steps of this run")
        if snaps.shape[0] not in implied.values():
            wanted = " or ".join(str(e) for e in sorted(set(implied.values())))
            refuse(f"it holds {snaps.shape[0]} snapshots, but step {step} implies {wanted}")

    def __call__(self, n: int, u: np.ndarray, snapshots: list) -> None:
        """Offered after every step: write when due.

        Parameters
        ----------
        n, u, snapshots
            As for :meth:`write`.
        """
        if self.due(n):
            self.write(n, u, snapshots)
            self.written_at()

    def due(self, n: int) -> bool:
        """Whether the state after step n is to be written (every ``every_steps`` steps, else every ``every_s``)."""
        return (self.every_steps is not None and n % self.every_steps == 0) or \
            (self.every_steps is None and time.perf_counter() - self.last >= self.every_s)

    def written_at(self) -> None:
        """Note that a write just finished (the clock of ``every_s``)."""
        self.last = time.perf_counter()

    def write(self, n: int, u: np.ndarray, snapshots: list, extra: dict | None = None) -> None:
        """Write the state after step n and the snapshots so far, atomically.

        Parameters
        ----------
        n : int
            The step just completed.
        u : numpy.ndarray
            The state after it.
        snapshots : list of numpy.ndarray
            The snapshots stored up to step n.
        extra : dict of numpy.ndarray, optional
            What else the run needs to go on exactly (a moving run's diffusion-limit estimate,
            :meth:`~.motion.DiffusionSubsteps.state`); :attr:`extra` after :meth:`load`.
        """
        self.path.parent.mkdir(parents=True, exist_ok=True)
        snaps = np.stack(snapshots) if snapshots else np.zeros((0,) + u.shape)
        arrays = {f"extra_{k}": np.asarray(v) for k, v in (extra or {}).items()}
        atomic_write(self.path, lambda f: np.savez(f, key=self.key, step=n, substeps=self.substeps, state=u,
                                               snapshots=snaps, **arrays), binary=True)
        self.written += 1

    def remove(self) -> None:
        """Delete the checkpoint file, if there is one."""
        if self.path.exists():
            os.unlink(self.path)
