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

from .path import check_step, strain_path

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
    - ``snapshot_labels(strains, every)``: step index -> label of the packings to keep.
    """

    name = "base"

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
