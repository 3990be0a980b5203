"""Rows, checkpoints and exact resume of the strain- and volume-step runs.

NOTE (exact resume): a resumed run must be the same run, bit for bit, through plastic events.
A fresh LAMMPS instance sums forces in another order than one that has run for a while (atom
sorting, neighbour-list builds, wrapped images), and a plastic event amplifies that round-off
to O(1) differences in sigma. So a run's continuation is made a pure function of its stored
state: at every checkpoint (every ``every``-th step, a deterministic point of the path) the
rows and the checkpoint packing are stored in one transaction AND the run itself closes its
LAMMPS instance and opens a fresh one from that packing — exactly what a resume does. Rows
flushed between checkpoints (``seconds``) are stored rows only; a resume starts from the last
checkpoint, recomputes the steps after it, checks that they equal the stored rows bit for bit
(`ResumeMismatchError` otherwise) and stores only what is new.
"""
from __future__ import annotations

import time
from typing import Optional, Sequence

import numpy as np

from ..packing import Packing

__all__ = ["RowSink", "ResumeMismatchError", "checkpoint_packing", "session_packing", "CHECKPOINT_KEYS"]

#: keys a checkpoint packing carries in its info (stripped before a session is opened from it)
CHECKPOINT_KEYS = ("checkpoint_step", "controller")


class ResumeMismatchError(RuntimeError):
    """A resumed run recomputed a stored step and got other numbers: it is not the same run."""


def checkpoint_packing(packing: Packing, index: int, controller_state: Optional[dict] = None) -> Packing:
    """A copy of ``packing`` labelled as the checkpoint of step ``index`` (and the controller's
    state), as stored and as the session is reopened from."""
    ck = packing.copy()
    ck.info = dict(ck.info)
    ck.info["checkpoint_step"] = int(index)
    if controller_state:
        ck.info["controller"] = dict(controller_state)
    return ck


def session_packing(ck: Packing) -> Packing:
    """The packing a session is opened from: ``ck`` without the checkpoint's own info keys (so
    that the packings a run yields do not depend on where it was checkpointed)."""
    p = ck.copy()
    p.info = {k: v for k, v in ck.info.items() if k not in CHECKPOINT_KEYS}
    return p


class RowSink:
    """Buffered rows of one run, flushed to its store (``store`` None: kept in memory only).

    ``add(index, row)`` buffers a row (a dict of scalars, ``index`` its position in the log);
    ``checkpoint(packing)`` stores the buffered rows with the checkpoint packing in one
    transaction; rows are also flushed alone once ``seconds`` have passed. ``stored``: the log
    already in the store when resuming; rows at indices it holds are compared on ``compare``
    and not stored again.
    """

    def __init__(self, store, run: str, seconds: float, stored: Optional[dict] = None,
                 compare: Sequence[str] = ()):
        self.store, self.run, self.seconds = store, run, float(seconds)
        self.buf: dict = {}
        self.snapshots: dict = {}
        self.stored = stored or {}
        self.n_stored = len(next(iter(self.stored.values()))) if self.stored else 0
        self.compare = tuple(compare)
        self._t = time.monotonic()

    def add(self, index: int, row: dict, snapshots: Optional[dict] = None):
        if index < self.n_stored:
            self._verify(index, row)
        else:
            for k, v in row.items():
                self.buf.setdefault(k, []).append(v)
        if snapshots:
            self.snapshots.update(snapshots)
        if self.store is not None and time.monotonic() - self._t >= self.seconds:
            self.flush()

    def _verify(self, index, row):
        bad = [k for k in self.compare if k in self.stored and k in row
               and not _same_bits(self.stored[k][index], row[k])]
        if bad:
            raise ResumeMismatchError(
                f"run '{self.run}': the resumed run recomputed step {index} and got other values of {bad} "
                f"than stored ({[(k, self.stored[k][index], row[k]) for k in bad][:3]}): it is not the same "
                "run. Start it again with overwrite=True (and report this: resumes are meant to be exact)")

    def checkpoint(self, packing: Packing, **kw):
        self.snapshots["checkpoint"] = packing
        self.flush(**kw)

    def flush(self, **kw):
        if self.store is not None and (self.buf or self.snapshots or kw):
            self.store.append_log(self.run, {k: np.asarray(v) for k, v in self.buf.items()},
                                  snapshots=self.snapshots, **kw)
        self.buf, self.snapshots, self._t = {}, {}, time.monotonic()


def _same_bits(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype.kind == "f" or b.dtype.kind == "f":
        a, b = a.astype(float), b.astype(float)
        return bool(np.array_equal(a, b) or (np.isnan(a) and np.isnan(b)))
    return bool(np.array_equal(a, b))
