"""Adaptive tuning of the swap-MC displacement during equilibration (used by `driver` and
`grow`; its own module so that neither imports the other)."""
from __future__ import annotations

import numpy as np

from .state import MCState

__all__ = ["TUNE_BLOCK", "tuned_run"]

TUNE_BLOCK = 10


def tuned_run(st: MCState, sweeps: int, swap_fraction: float = 0.2, delta: float = 0.1,
              target: float = 0.35, block: int = TUNE_BLOCK, swap_window=None) -> float:
    """Run ``sweeps`` sweeps adapting the max displacement towards acceptance ``target`` after
    every ``block`` sweeps (equilibration only: adaptation breaks detailed balance).
    Returns the final delta."""
    done = 0
    while done < sweeps:
        k = min(block, sweeps - done)
        delta = _tune_block(st, k, delta, swap_fraction, target, swap_window)
        done += k
    return delta


def _tune_block(st, k, delta, swap_fraction, target, swap_window=None):
    c0 = st.counts.copy()
    st.run(k * st.n, delta, swap_fraction, swap_window)
    tried = st.counts[0] - c0[0]
    if tried:
        acc = (st.counts[1] - c0[1]) / tried
        # NOTE: bounded multiplicative update: converges in a few blocks, never jumps
        lmax = 0.25 * float(st.box[: st.d].min())
        delta = float(np.clip(delta * np.clip(acc / target, 0.5, 1.5), 1e-5, lmax))
    return delta
