"""Checkpoints of long S-SPH runs, and resuming from them.

A checkpoint holds the state after step n, the snapshots stored so far and a
fingerprint of the resolved scene and basis.  It is written atomically (to a
temporary name, then renamed), at most every ``every_s`` seconds of wall
time (or every ``every_steps`` steps), so an interrupted run loses at most
that much work.  Resuming continues the same march from step n + 1 — same
steps, times and arithmetic — so the result equals the uninterrupted run's.
"""
from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path

import numpy as np

from ..errors import SSPHError
from ..files import atomic_write

FILE = "checkpoint.npz"


#: Scene tables that do not change a run's result.
RUN_NEUTRAL_KEYS = ("compare",)


def fingerprint(scene_data: dict, basis_size: int, dt: float | None = None, n_steps: int | None = None) -> str:
    """The resolved scene, the basis size and the step actually used (``time.dt = "auto"`` resolves per run).

    The ``compare`` table (what ``ssph compare`` measures against) does not
    change a run, so it is left out: editing it keeps checkpoints resumable.

    Parameters
    ----------
    scene_data : dict
        The resolved scene; its ``compare`` table is ignored.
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
            When the file cannot be read as a checkpoint, or belongs to another scene, order or step.
        """
        if not self.path.exists():
            return None
        try:
            with np.load(self.path, allow_pickle=False) as data:
                key, step, k = str(data["key"]), int(data["step"]), int(data["substeps"])
                state = data["state"]
                stored = list(data["snapshots"]) if data["snapshots"].size else []
        except (OSError, KeyError, ValueError) as exc:
            raise SSPHError(f"{self.path}: not a readable checkpoint ({exc}); delete it to start afresh") from None
        if key != self.key or k != substeps:
            raise SSPHError(f"{self.path}: the checkpoint belongs to a different scene, order or time step; "
                            f"delete it (or run without --resume) to start afresh")
        return step, state, stored

    def __call__(self, n: int, u: np.ndarray, snapshots: list) -> None:
        """Offered after every step: write when due.

        Parameters
        ----------
        n, u, snapshots
            As for :meth:`write`.
        """
        now = time.perf_counter()
        due = (self.every_steps is not None and n % self.every_steps == 0) or \
            (self.every_steps is None and now - self.last >= self.every_s)
        if due:
            self.write(n, u, snapshots)
            self.last = time.perf_counter()

    def write(self, n: int, u: np.ndarray, snapshots: list) -> None:
        """Write the state after step n and the snapshots so far, atomically.

        Parameters
        ----------
        n : int
            The step just completed.
        u : numpy.ndarray
            The state after it.
        snapshots : list of numpy.ndarray
            The snapshots stored up to step n.
        """
        self.path.parent.mkdir(parents=True, exist_ok=True)
        snaps = np.stack(snapshots) if snapshots else np.zeros((0,) + u.shape)
        atomic_write(self.path, lambda f: np.savez(f, key=self.key, step=n, substeps=self.substeps, state=u,
                                               snapshots=snaps), binary=True)
        self.written += 1

    def remove(self) -> None:
        """Delete the checkpoint file, if there is one."""
        if self.path.exists():
            os.unlink(self.path)
