"""Compression quench to jamming and compression to a target pressure (paper: Methods,
"Simulation protocol of compression quench"; O'Hern et al. 2003).

Protocol (all thresholds are parameters with the paper's defaults):
1. Switch to soft spheres, minimise. Jammed <=> energy per particle > ``e_jam`` (1e-13).
2. Jammed -> decompress by dphi, else compress by dphi (affine rescaling of the box at fixed
   diameters == inflating/deflating the spheres), minimise (FIRE, mean residual force per
   particle < ``tol``, 1e-11). dphi starts at ``dphi0`` (1e-4) and halves whenever the state
   flips jammed <-> unjammed. Stop when dphi < ``dphi_min`` (1e-6) and jammed: phi_j.
3. Compress in steps of ``dphi_p`` (1e-5) until P >= P0.
4. Optional refinement (``p_rtol``): bisection in phi between the last state below P0 and the
   first above, each trial minimised from the state below, until |P - P0| <= p_rtol * P0.
   NOTE: near jamming P(phi) jumps as contacts form, so the plain 1e-5 steps overshoot
   (measured at N = 256: P = 1.16e-2 for P0 = 1e-2); the pressure actually reached is stored.

Early stop (``early_unjammed_stop``, default True): a minimisation is halted once E/N falls below
``e_jam`` -- that state can only end unjammed, so the protocol's decision is unchanged while the
slow final decay of the last overlaps is skipped (see benchmarks/bench_quench.py for phi_j
distributions with and without it).
"""
from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from .contacts import coordination
from .lammps_runtime import FireParams, LammpsSession, NotConvergedError
from .minimizers import relax as relax_min, resolve_minimizer
from .packing import Packing
from .provenance import provenance

__all__ = ["QuenchProtocol", "QuenchResult", "quench"]


@dataclass
class QuenchProtocol:
    """Parameters of the quench (defaults = the paper's)."""

    e_jam: float = 1e-13          # jammed if energy per particle > e_jam
    dphi0: float = 1e-4           # initial compression/decompression step
    dphi_min: float = 1e-6        # stop when dphi < dphi_min and jammed
    dphi_p: float = 1e-5          # compression step towards P0
    p_rtol: Optional[float] = 0.02  # refinement tolerance on P0 (None: no refinement)
    max_refine: int = 30
    max_steps: int = 100_000
    early_unjammed_stop: bool = True
    k_v: float = 1e3
    pair: str = "types"
    fire: FireParams = field(default_factory=FireParams)

    def validate(self):
        for name in ("e_jam", "dphi0", "dphi_min", "dphi_p", "k_v"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0 and math.isfinite(v)):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if self.dphi_min >= self.dphi0:
            raise ValueError(f"dphi_min ({self.dphi_min}) must be smaller than dphi0 ({self.dphi0})")
        if self.p_rtol is not None and not (0 < self.p_rtol < 1):
            raise ValueError(f"p_rtol must be in (0, 1) or None, got {self.p_rtol!r}")
        self.fire.validate()
        return self


@dataclass
class QuenchResult:
    """Result of `quench`. ``packing``: state at P0; ``packing_jammed``: state at phi_j."""

    packing: Packing
    packing_jammed: Packing
    phi_j: float
    phi0: float
    p0: float
    pressure: float
    pressure_jammed: float
    energy_per_particle: float
    z: float
    z_nonrattler: float
    n_rattlers: int
    z_jammed: float
    z_nonrattler_jammed: float
    converged: bool
    message: str
    n_minimizations: int
    iterations: int
    wall_time: float
    log: dict
    params: dict
    provenance: dict

    def summary(self) -> dict:
        keys = ("phi_j", "phi0", "p0", "pressure", "pressure_jammed", "energy_per_particle", "z", "z_nonrattler",
                "n_rattlers", "z_jammed", "z_nonrattler_jammed", "converged", "message", "n_minimizations",
                "iterations", "wall_time")
        return {k: getattr(self, k) for k in keys}


def _protocol(protocol: Optional[QuenchProtocol], kw: dict) -> QuenchProtocol:
    proto = copy.deepcopy(protocol) if protocol is not None else QuenchProtocol()  # never mutate the caller's
    if "minimizer" in kw:   # a name of granshear.minimizers.MINIMIZERS, a FireParams/NewtonParams, or None
        proto.fire = resolve_minimizer(kw.pop("minimizer"))
    fire_keys = set(type(proto.fire).__dataclass_fields__)
    fire_kw = {k: kw.pop(k) for k in list(kw) if k in fire_keys}
    for k, v in kw.items():
        if k not in QuenchProtocol.__dataclass_fields__:
            raise TypeError(f"quench() got an unknown protocol parameter {k!r}; known: "
                            f"{sorted(set(QuenchProtocol.__dataclass_fields__) | fire_keys)}")
        setattr(proto, k, v)
    if fire_kw:
        for k, v in fire_kw.items():
            setattr(proto.fire, k, v)
    return proto.validate()


def quench(packing: Packing, p0: float, protocol: Optional[QuenchProtocol] = None, progress: bool = False,
           log_path=None, **kw) -> QuenchResult:
    """Quench ``packing`` to jamming (phi_j), then compress it to pressure ``p0``.

    Parameters: ``p0`` > 0 in units k_v/D^d (paper: 1e-2 near jamming, 10 over-compressed);
    protocol fields (``e_jam``, ``dphi0``, ``dphi_min``, ``dphi_p``, ``p_rtol``, ``k_v``,
    ``pair``, ...), ``minimizer`` (a name of `granshear.minimizers.MINIMIZERS`; every
    minimisation goes through `granshear.minimizers.relax`) and FIRE fields (``tol``, ``dt``,
    ``tmax``, ``min_style``, ``maxiter``) as keywords. Raises `NotConvergedError` if any minimisation fails (never accepted silently).
    """
    if not isinstance(packing, Packing):
        raise TypeError(f"packing must be a granshear.Packing, got {type(packing).__name__}")
    if not (isinstance(p0, (int, float, np.floating)) and p0 > 0 and math.isfinite(p0)):
        raise ValueError(f"p0 (target pressure) must be a finite number > 0, got {p0!r}")
    proto = _protocol(protocol, dict(kw))
    t0 = time.perf_counter()
    log = {k: [] for k in ("phase", "phi", "dphi", "jammed", "energy_per_particle", "pressure", "iterations",
                           "mean_force", "status")}
    n_min = 0
    iters = 0
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(desc="quench", unit=" minimisations", leave=False)

    with LammpsSession(packing, k_v=proto.k_v, pair=proto.pair, log=log_path) as s:

        def relax(phase, dphi):
            nonlocal n_min, iters
            halt = proto.e_jam if (proto.early_unjammed_stop and phase == "jam") else -1.0
            r = relax_min(s, proto.fire, halt)
            n_min += 1
            iters += r.iterations
            P = s.pressure()
            jam = r.energy_per_particle > proto.e_jam
            for k, v in (("phase", phase), ("phi", s.phi()), ("dphi", dphi), ("jammed", jam),
                         ("energy_per_particle", r.energy_per_particle), ("pressure", P),
                         ("iterations", r.iterations), ("mean_force", r.mean_force), ("status", r.status)):
                log[k].append(v)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(phi=f"{s.phi():.6f}", dphi=f"{dphi:.1e}", P=f"{P:.2e}")
            return jam, P

        # --- 1-2: find phi_j
        jam, P = relax("jam", 0.0)
        dphi = proto.dphi0
        steps = 0
        while True:
            if dphi < proto.dphi_min and jam:
                break
            steps += 1
            if steps > proto.max_steps:
                raise NotConvergedError(f"quench did not find phi_j within max_steps={proto.max_steps} "
                                        f"(phi = {s.phi():.6f}, dphi = {dphi:.2e})")
            phi = s.phi()
            target = phi - dphi if jam else phi + dphi
            if not (0 < target < 1):
                raise ValueError(f"quench stepped to an impossible packing fraction {target}")
            s.set_phi(target)
            new_jam, P = relax("jam", dphi)
            if new_jam != jam:
                dphi /= 2.0
            jam = new_jam
        phi_j = s.phi()
        pj = s.packing(stage="jammed")
        P_j = s.pressure()

        # --- 3: compress to P0
        prev_state = None
        while P < p0:
            steps += 1
            if steps > proto.max_steps:
                raise NotConvergedError(f"compression to P0={p0} exceeded max_steps={proto.max_steps} (P={P:.3e})")
            prev_state = (s.packing(), s.phi(), P)
            if s.phi() + proto.dphi_p >= 0.999:
                raise ValueError(f"p0 = {p0:g} is unreachable for this model: P = {P:.4g} at phi = {s.phi():.4f} "
                                 f"(k_v = {proto.k_v:g}; P grows ~ k_v (phi - phi_j)/3): choose a smaller p0")
            s.set_phi(s.phi() + proto.dphi_p)
            _, P = relax("compress", proto.dphi_p)

        # --- 4: refinement by bisection in phi (each trial from the state below P0)
        message = "converged"
        if proto.p_rtol is not None and abs(P - p0) > proto.p_rtol * p0 and prev_state is not None:
            lo_pack, lo_phi, lo_P = prev_state
            hi_phi, hi_P = s.phi(), P
            best = (abs(P - p0), s.packing(), P)
            for _ in range(proto.max_refine):
                mid = 0.5 * (lo_phi + hi_phi)
                s.load(lo_pack)
                s.set_phi(mid)
                _, Pm = relax("refine", mid - lo_phi)
                if abs(Pm - p0) < best[0]:
                    best = (abs(Pm - p0), s.packing(), Pm)
                if abs(Pm - p0) <= proto.p_rtol * p0:
                    break
                if Pm < p0:
                    lo_pack, lo_phi, lo_P = s.packing(), mid, Pm
                else:
                    hi_phi, hi_P = mid, Pm
            if best[0] > proto.p_rtol * p0:
                message = (f"refinement reached P = {best[2]:.4e}, outside p_rtol={proto.p_rtol} of P0={p0} "
                           f"after {proto.max_refine} bisections (P jumps as contacts form); stored as reached")
            s.load(best[1])
            s._evaluate()
            P = s.pressure()
        final = s.packing(stage="quenched", p0=float(p0))
        epa = s.energy_per_particle()
    if bar is not None:
        bar.close()
    cz = coordination(final)
    cj = coordination(pj)
    wall = time.perf_counter() - t0
    params = dict(p0=float(p0), **{k: getattr(proto, k) for k in QuenchProtocol.__dataclass_fields__ if k != "fire"},
                  fire=proto.fire.__dict__)
    conv = dict(n_minimizations=n_min, iterations=iters, tol=proto.fire.tol,
                max_mean_force=float(np.max([m for m, st in zip(log["mean_force"], log["status"])
                                             if st == "converged"] or [0.0])))
    final.info.update(phi_j=phi_j, p0=float(p0), pressure=P)
    return QuenchResult(
        packing=final, packing_jammed=pj, phi_j=float(phi_j), phi0=float(final.phi), p0=float(p0), pressure=float(P),
        pressure_jammed=float(P_j), energy_per_particle=float(epa), z=cz["z"], z_nonrattler=cz["z_nonrattler"],
        n_rattlers=cz["n_rattlers"], z_jammed=cj["z"], z_nonrattler_jammed=cj["z_nonrattler"], converged=True,
        message=message, n_minimizations=n_min, iterations=iters, wall_time=wall,
        log={k: np.asarray(v) for k, v in log.items()}, params=params,
        provenance=provenance(params=params, seed=packing.info.get("seed"), wall_time=wall, convergence=conv))


def store_quench(store, name: str, start: Packing, res: QuenchResult, overwrite: bool = False):
    """Write a quench run: params/provenance, the step log, the start, jammed and P0 packings."""
    store.create_run(name, "quench", res.params, overwrite=overwrite, provenance_=res.provenance)
    log = {k: (v.astype("S") if v.dtype.kind == "U" else v) for k, v in res.log.items()}
    store.append_log(name, log)
    store.finish_run(name, res.summary(), snapshots={"start": start, "jammed": res.packing_jammed,
                                                     "p0": res.packing})
