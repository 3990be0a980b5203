"""Step controllers: which strains an AQS run visits (the runner's step-controller seam).

The runner (`granshear.shear.runner.run_path`) asks its controller for the next target strain,
does the step, and shows the controller the state before and after it; the controller accepts
the step or rejects it (the runner then restores the state before it and asks again). The
controller's state goes into every checkpoint, so a resumed run continues the same path.

`FixedSteps(step)` is the paper's protocol: equal steps of at most ``step`` on each leg of the
waypoints (`granshear.shear.path.strain_path`), never rejecting.
"""
from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

from .path import check_step, leg_steps, strain_path

__all__ = ["StepController", "FixedSteps"]


class StepController:
    """Interface of a step controller (subclass it; see `FixedSteps`).

    - ``plan(waypoints)``: once, before the run (strains to pass through, in order);
    - ``next_target(step)``: the next strain to visit from the accepted `ShearStep` ``step``,
      or None when the path is done;
    - ``review(before, after)``: True accepts ``after``; False rejects it (the runner restores
      ``before`` and calls ``next_target(before)`` again);
    - ``state()`` / ``load_state(d)``: a JSON-able dict stored with each checkpoint;
    - ``expected_steps``: accepted steps for progress bars (None if unknown);
    - ``snapshot_labels(strains, every)``: step index -> label of the packings to keep (an
      object with ``.get(index)``);
    - ``columns``: extra log columns the controller writes into ``after.extra`` on acceptance.
    """

    name = "base"
    columns: tuple = ()

    def plan(self, waypoints: Sequence[float]):
        raise NotImplementedError

    def next_target(self, step) -> Optional[float]:
        raise NotImplementedError

    def review(self, before, after) -> bool:
        return True

    def state(self) -> dict:
        return {}

    def load_state(self, state: dict):
        pass

    @property
    def expected_steps(self) -> Optional[int]:
        return None

    def snapshot_labels(self, strains: Sequence[float], every: Optional[int]) -> dict:
        return {}


class FixedSteps(StepController):
    """Equal steps of at most ``step`` on each leg of the waypoints (the paper: 1e-4); the
    step index k visits ``strain_path(waypoints, step)[k]`` exactly (no accumulated round-off)."""

    name = "fixed"

    def __init__(self, step: float):
        self.step = check_step(step)
        self.path: Optional[np.ndarray] = None

    def plan(self, waypoints):
        self.path = strain_path(waypoints, self.step)

    def next_target(self, step) -> Optional[float]:
        k = int(step.index) + 1
        return float(self.path[k]) if k < len(self.path) else None

    def state(self) -> dict:
        return {"controller": self.name}

    @property
    def expected_steps(self) -> int:
        return len(self.path) - 1

    def snapshot_labels(self, strains, every) -> dict:
        path, labels = self.path, {}
        for e in sorted(float(x) for x in (strains or ())):
            k = int(np.argmin(np.abs(path - e)))
            if abs(path[k] - e) > 0.51 * self.step:
                raise ValueError(f"snapshot strain {e} is not on the strain path {path[0]} .. {path[-1]}")
            labels[k] = f"step{k:07d}"
        if every:
            for k in range(0, len(path), int(every)):
                labels[k] = f"step{k:07d}"
        labels[len(path) - 1] = "final"
        return labels


def _leg_ends(waypoints, step) -> list:
    """Indices into ``strain_path(waypoints, step)`` of every waypoint (leg ends)."""
    w = [float(x) for x in waypoints]
    return [0] + np.cumsum([leg_steps(a, b, step) for a, b in zip(w[:-1], w[1:])]).astype(int).tolist()


class AdaptiveSteps(StepController):
    """Event-resolved adaptive strain steps (issue 15): large steps on elastic stretches, the
    fine ``step`` at every plastic event.

    The visited strains are a subset of the fixed path ``strain_path(waypoints, step)`` (the
    same floats), so a curve shares its strains exactly with the fixed-``step`` run. From the
    last accepted fine index i the trial goes to i + h (never across a waypoint), h a number of
    fine steps, 1 <= h <= max_step/step. A trial is an *event* when

    - the stress drops: d (sigma_after - sigma_before) < -(stress_drop * max(P_before, P_after)
      + stress_atol) (d = +1 on a forward leg, -1 on a backward one; stress_atol = 1e-8, the
      atlas' unjamming pressure, keeps the round-off of unjammed states, sigma ~ 1e-10, from
      counting as drops);
    - the work check fails: |U_after - U_before - V (sigma_before + sigma_after)/2 d_eps| >
      work_rtol * V |sigma_mean d_eps| + work_atol * N (U = N E/N; elastically dU/deps = V sigma,
      so a dissipative event shows here even when it cancels in sigma; work_atol = 1e-10 per
      particle is far below a jammed step's work, ~1e-7 at P0 = 1e-2, and far above an unjammed
      one's, ~1e-13);
    - the jammed state changes: (E/N > e_jam) before and after differ.

    An event in a trial of more than one fine step rejects it (the runner restores the state
    before) and starts a bisection: the event lies in (i, bound], and each next trial halves
    what is left of that interval, so it is finally crossed in one fine step with the states
    right before and after it recorded (~log2(max_step/step) + 1 minimisations per event). If
    the bound is reached without an event (the event was an artefact of the long step) the
    bisection ends. After an event h = 1; after ``grow_after`` quiet steps in a row h doubles,
    up to max_step/step. Extra log columns: ``fine_index`` (index into
    the fixed path), ``trials`` (minimisations spent on this row, rejected ones included),
    ``trial_iterations`` (their minimiser iterations), ``event`` (1 if the step was an event).
    """

    name = "adaptive"
    columns = ("fine_index", "trials", "trial_iterations", "event")

    def __init__(self, step: float, max_step: float, grow_after: int = 1, stress_drop: float = 1e-4,
                 stress_atol: float = 1e-8, work_rtol: float = 1e-2, work_atol: float = 1e-10,
                 e_jam: float = 1e-13):
        self.step = check_step(step)
        self.max_step = check_step(max_step, "max_step")
        if self.max_step < self.step * (1 - 1e-12):
            raise ValueError(f"max_step ({max_step:g}) must be >= step ({step:g})")
        if isinstance(grow_after, bool) or not isinstance(grow_after, (int, np.integer)) or grow_after < 1:
            raise ValueError(f"grow_after (quiet steps before the step doubles) must be an integer >= 1, "
                             f"got {grow_after!r}")
        for name, v in (("stress_drop", stress_drop), ("stress_atol", stress_atol), ("work_rtol", work_rtol),
                        ("work_atol", work_atol), ("e_jam", e_jam)):
            if isinstance(v, bool) or not (isinstance(v, (int, float, np.floating)) and np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} (event threshold) must be a finite number >= 0, got {v!r}")
        self.hmax = max(1, int(np.floor(self.max_step / self.step + 1e-9)))
        self.grow_after, self.stress_drop, self.work_rtol = int(grow_after), float(stress_drop), float(work_rtol)
        self.work_atol, self.e_jam, self.stress_atol = float(work_atol), float(e_jam), float(stress_atol)
        self.path = None
        self.i, self.h, self.quiet, self.pending, self.bound = 0, 1, 0, None, None
        self.trials, self.trial_iterations = 0, 0

    def plan(self, waypoints):
        self.path = strain_path(waypoints, self.step)
        self.ends = _leg_ends(waypoints, self.step)
        if self.hmax > 1:
            legs = np.diff(self.ends)
            if np.any(legs < self.hmax):
                raise ValueError(f"max_step ({self.max_step:g}) is longer than a leg of the strain path "
                                 f"({float(np.min(np.abs(np.diff(np.asarray(waypoints, float))))):g}): choose "
                                 "max_step <= the shortest leg")

    def next_target(self, step) -> Optional[float]:
        if self.i >= len(self.path) - 1:
            return None
        nxt_end = next(e for e in self.ends if e > self.i)
        if self.bound is not None and self.bound > self.i:
            # bisecting: an event lies in (i, bound]; halve what is left of that interval
            self.pending = self.i + max(1, (self.bound - self.i) // 2)
        else:
            self.bound = None
            self.pending = min(self.i + self.h, nxt_end)
        return float(self.path[self.pending])

    def _event(self, before, after) -> bool:
        leg = next(k for k, e in enumerate(self.ends) if e >= self.pending)
        d = 1.0 if self.path[self.ends[leg]] > self.path[self.ends[leg - 1]] else -1.0
        P = max(abs(before.pressure), abs(after.pressure))
        if d * (after.stress - before.stress) < -(self.stress_drop * P + self.stress_atol):
            return True
        n = after.packing.n
        vol = float(np.prod(after.packing.box))
        de = after.strain - before.strain
        work = vol * 0.5 * (before.stress + after.stress) * de
        dU = n * (after.energy - before.energy)
        if abs(dU - work) > self.work_rtol * abs(work) + self.work_atol * n:
            return True
        return (before.energy > self.e_jam) != (after.energy > self.e_jam)

    def review(self, before, after) -> bool:
        self.trials += 1
        self.trial_iterations += int(after.iterations)
        s = self.pending - self.i
        event = self._event(before, after)
        if event and s > 1:
            self.bound, self.h, self.quiet = self.pending, 1, 0
            return False
        after.extra = {"fine_index": int(self.pending), "trials": self.trials,
                       "trial_iterations": self.trial_iterations, "event": int(event)}
        self.trials, self.trial_iterations = 0, 0
        self.i = self.pending
        if event:
            self.bound, self.h, self.quiet = None, 1, 0
        elif self.bound is None:
            self.quiet += 1
            if self.quiet >= self.grow_after:
                self.h, self.quiet = min(2 * self.h, self.hmax), 0
        return True

    def state(self) -> dict:
        return {"controller": self.name, "i": int(self.i), "h": int(self.h), "quiet": int(self.quiet),
                "bound": None if self.bound is None else int(self.bound)}

    def load_state(self, state: dict):
        if state.get("controller") != self.name:
            raise ValueError(f"the checkpoint holds the state of controller {state.get('controller')!r}, "
                             f"not {self.name!r}")
        self.i, self.h, self.quiet = int(state["i"]), int(state["h"]), int(state["quiet"])
        self.bound = None if state.get("bound") is None else int(state["bound"])

    def snapshot_labels(self, strains, every):
        if strains:
            raise ValueError("snapshot_strains are not supported with adaptive steps (max_step): use "
                             "snapshot_every (accepted steps) or fixed steps")
        return _EveryLabels(every)


class _EveryLabels:
    """Labels ``step0000123`` of every ``every``-th accepted step (the runner labels the last one
    'final' itself: its index is not known in advance)."""

    def __init__(self, every):
        self.every = int(every) if every else 0

    def get(self, k, default=None):
        return f"step{k:07d}" if self.every and k % self.every == 0 else default
