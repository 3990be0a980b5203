"""Result objects of the strain-path runs (`ShearResult`, `CycleResult`) and their
reconstruction from a store."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from ..packing import Packing

__all__ = ["ShearResult", "CycleResult", "make_result", "result_from_store"]


@dataclass
class ShearResult:
    """A strain path's curve: arrays indexed by step (index 0 = the initial state).

    strain, stress (sigma = -pxy), pressure, energy (per particle), iterations, z,
    z_nonrattler, mean_force, flips (per-step seconds: ``log["wall_time"]``; ``wall_time`` is the
    total); ``packing``: the final state (box tilt set,
    ``info['strain']`` the accumulated strain); ``snapshots``: label -> Packing; ``log``: all
    columns; ``run``/``store_path`` where it was stored (None if not).
    """

    log: dict
    packing: Packing
    snapshots: dict
    params: dict
    wall_time: float
    run: Optional[str] = None
    store_path: Optional[str] = None
    resumed_from: int = -1

    def __getattr__(self, name):
        log = self.__dict__.get("log", {})
        if name in log:
            return log[name]
        raise AttributeError(name)

    @property
    def n_steps(self) -> int:
        return len(self.log["strain"]) - 1

    def summary(self) -> dict:
        lg = self.log
        return dict(n_steps=self.n_steps, strain_final=float(lg["strain"][-1]), stress_final=float(lg["stress"][-1]),
                    stress_max=float(np.max(lg["stress"])), pressure_final=float(lg["pressure"][-1]),
                    iterations_total=int(np.sum(lg["iterations"])),
                    iterations_median=float(np.median(lg["iterations"][1:])) if self.n_steps else 0.0,
                    wall_time=self.wall_time, resumed_from=self.resumed_from)


@dataclass
class CycleResult(ShearResult):
    """A cyclic path; ``residual_stress`` = sigma_before(eps=0) - sigma_after(eps=0) (SM S6)."""

    residual_stress: float = float("nan")
    zero_strain_stress: Optional[np.ndarray] = None

    def summary(self) -> dict:
        out = super().summary()
        out["residual_stress"] = self.residual_stress
        return out


def make_result(kind, log, snapshots, params, wall, run, path, resumed):
    final = snapshots.get("final")
    cls = CycleResult if kind in ("cycle", "anneal") else ShearResult
    res = cls(log=log, packing=final, snapshots=snapshots, params=params, wall_time=wall, run=run,
              store_path=path, resumed_from=resumed)
    if cls is CycleResult:
        zero = np.abs(log["strain"]) < 1e-12
        res.zero_strain_stress = log["stress"][zero]
        if zero.sum() >= 2:
            res.residual_stress = float(res.zero_strain_stress[0] - res.zero_strain_stress[-1])
    return res


def result_from_store(st, run, kind, resumed, finish=False, wall=None):
    log = st.read_log(run)
    labels = [x for x in st.run_packings(run) if x not in ("checkpoint",)]
    snaps = {lab: st.read_run_packing(run, lab) for lab in labels}
    if "final" not in snaps and "checkpoint" in st.run_packings(run):
        snaps["final"] = st.read_run_packing(run, "checkpoint")
    attrs = st.run_attrs(run)
    res = make_result(kind, log, snaps, attrs["params"], wall if wall is not None else
                      float(np.sum(log.get("wall_time", [0.0]))), run, str(st.path), resumed)
    if finish:
        st.finish_run(run, res.summary())
    return res
