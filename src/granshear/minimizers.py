"""The minimiser switch: which method relaxes a `LammpsSession` after each strain/volume step.

Every protocol that minimises (AQS, cyclic shear, mechanical annealing, decompression,
compression to P0) goes through `relax`, so a new method is added here once and is then
available everywhere through the same ``minimizer=`` argument. `MINIMIZERS` lists the names
accepted (name -> one-line description).

Convergence is always the paper's rule (mean residual force per particle < tol, Methods), and a
method that fails raises `NotConvergedError` (nothing unconverged is accepted silently).
"""
from __future__ import annotations

from dataclasses import asdict
from typing import Optional

from .lammps_runtime import FireParams, LammpsSession, MinimizeResult

__all__ = ["MINIMIZERS", "resolve_minimizer", "relax"]

#: name -> one-line description of every minimiser ``minimizer=`` accepts (``None`` = the default).
MINIMIZERS = {
    "fire": "LAMMPS FIRE (the paper's minimiser), tmax = 2, mean residual force < tol",
    "cg": "LAMMPS conjugate gradient capped at max(2000, 20 N) iterations, then FIRE where CG stalls",
    "sd": "LAMMPS steepest descent (reference only; slow)",
    "quickmin": "LAMMPS quickmin damped dynamics (reference only)",
    "hftn": "LAMMPS Hessian-free truncated Newton (reference only)",
}


def resolve_minimizer(minimizer=None, **fire) -> FireParams:
    """The `FireParams` for ``minimizer`` (None = default, a `FireParams`, or a name of
    `MINIMIZERS`), with FireParams fields in ``fire`` overriding (never mutates the caller's)."""
    if minimizer is None:
        p = FireParams()
    elif isinstance(minimizer, FireParams):
        p = FireParams(**asdict(minimizer))
    elif isinstance(minimizer, str):
        if minimizer not in MINIMIZERS:
            raise ValueError(f"minimizer must be one of {sorted(MINIMIZERS)} (or a FireParams, or None), "
                             f"got {minimizer!r}")
        p = FireParams(min_style=minimizer)
    else:
        raise TypeError(f"minimizer must be a FireParams, a min_style string or None, got {type(minimizer).__name__}")
    for k, v in fire.items():
        if k not in FireParams.__dataclass_fields__:
            raise TypeError(f"unknown minimiser parameter {k!r}; known: {sorted(FireParams.__dataclass_fields__)}")
        setattr(p, k, v)
    return p.validate()


def relax(session: LammpsSession, params: FireParams, halt_energy_per_particle: float = -1.0,
          cg_maxiter: Optional[int] = None) -> MinimizeResult:
    """Minimise with ``params``; for ``min_style='cg'`` a hybrid: CG capped at ``cg_maxiter``
    iterations (default max(2000, 20 N)), then FIRE from where CG stopped if it had not met the
    rule. NOTE: measured here (2D, N = 64, k_v = 1e3): LAMMPS' CG met the paper's tolerance in
    ~400 iterations on most AQS steps but stalled (line-search alpha ~ 4e-3, force stuck at
    ~1e-2) on ~1 step in 8, around plastic events; FIRE then finishes in its usual ~2000.
    Returns the combined `MinimizeResult` (iterations summed)."""
    if params.min_style != "cg":
        return session.minimize(params, halt_energy_per_particle=halt_energy_per_particle)
    cap = cg_maxiter or max(2000, 20 * session.n)
    p_cg = FireParams(**{**asdict(params), "maxiter": min(cap, params.maxiter), "restarts": 0})
    r1 = session.minimize(p_cg, halt_energy_per_particle=halt_energy_per_particle, raise_on_failure=False)
    if r1.converged:
        return r1
    p_f = FireParams(**{**asdict(params), "min_style": "fire"})
    r2 = session.minimize(p_f, halt_energy_per_particle=halt_energy_per_particle)
    r2.iterations += r1.iterations
    r2.evaluations += r1.evaluations
    r2.wall_time += r1.wall_time
    r2.message = f"cg stopped on '{r1.stop_reason}' after {r1.iterations} iterations; then fire: {r2.message}"
    return r2
