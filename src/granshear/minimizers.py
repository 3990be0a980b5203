"""The minimiser switch: which method relaxes a `LammpsSession` after each strain/volume step.

Every protocol that minimises (AQS, cyclic shear, mechanical annealing, decompression,
compression to P0) goes through `relax`, so a new method is added here once and is then
available everywhere through the same ``minimizer=`` argument. `MINIMIZERS` lists the names
accepted (name -> one-line description).

Convergence is always the paper's rule (mean residual force per particle < tol, Methods), and a
method that fails raises `NotConvergedError` (nothing unconverged is accepted silently).
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, fields
from typing import Optional

import numpy as np

from .lammps_runtime import FireParams, LammpsSession, MinimizeResult
from .packing import to_cartesian, to_fractional

__all__ = ["MINIMIZERS", "NewtonParams", "PlbfgsParams", "SwitchParams", "resolve_minimizer", "stored_minimizer",
           "relax", "relax_switch", "switch_branch", "note_minimum", "UNJAMMED_FROM", "BUDGET_FIELDS", "same_but_budget",
           "record_budget_change"]

#: name -> one-line description of every minimiser ``minimizer=`` accepts (``None`` = the default).
MINIMIZERS = {
    "fire": "LAMMPS FIRE (the paper's minimiser), tmax = 2, mean residual force < tol",
    "cg": "LAMMPS conjugate gradient capped at max(2000, 20 N) iterations, then FIRE where CG stalls",
    "sd": "LAMMPS steepest descent (reference only; slow)",
    "quickmin": "LAMMPS quickmin damped dynamics (reference only)",
    "hftn": "LAMMPS Hessian-free truncated Newton (reference only)",
    "newton": "hybrid: LAMMPS FIRE to a mean force newton_switch, then Newton with line search on the "
              "contact Hessian (granshear.newton), certified by LAMMPS' forces; FIRE fallback",
    "plbfgs": "L-BFGS preconditioned by the Gauss-Newton stiffness of the touching and nearly touching pairs "
              "(granshear.plbfgs), certified by LAMMPS' forces; FIRE from the start state where it fails",
    "fire-plbfgs-unjammed": "per step: plbfgs (SwitchParams' plbfgs_* settings) where the sample is unjammed (E/N "
                            "of the last minimum < unjammed_energy, 1e-13: the paper's threshold), else the "
                            "paper's FIRE, bit for bit",
}


@dataclass
class _HybridParams(FireParams):
    """A minimiser of its own with LAMMPS FIRE phases (``fire()``: those phases' settings)."""

    def fire(self, **over) -> FireParams:
        """The plain FIRE settings (with ``over`` applied)."""
        kw = {f.name: getattr(self, f.name) for f in fields(FireParams)}
        kw.update(over)
        return FireParams(**kw)

    def _check(self, what: str, positive=(), counts=(), count_min: int = 0):
        super().validate()
        if self.min_style != "fire":
            raise ValueError(f"min_style of the {what}'s FIRE phases must be 'fire', got {self.min_style!r}")
        for name in positive:
            self._num(name, lambda v: v > 0, "> 0")
        for name in counts:
            self._integer(name, count_min)
        return self


@dataclass
class NewtonParams(_HybridParams):
    """`FireParams` (used by the FIRE phases) plus the Newton phase of ``minimizer="newton"``.

    newton_switch: FIRE runs until the mean residual force per particle is below it, then
    Newton takes over (`granshear.newton.newton_minimize`); newton_maxiter: Newton iterations
    before falling back to FIRE; newton_lam0: first Levenberg-Marquardt shift (x k_v) tried when
    the Hessian block is not positive definite; newton_max_move: largest displacement of one
    particle per Newton step (in mean diameters); newton_skin: Verlet skin of the contact model;
    newton_close: a predictor + Newton that stops below this mean force hands its state to FIRE
    (above it, FIRE restarts from the start state); newton_max_factorizations: sparse
    factorisations allowed per Newton phase (the dominant cost at N = 1000); newton_unjammed:
    Gauss-Newton to zero energy in unjammed states. NOTE: off by default: unjammed minima are
    degenerate and the minimiser's choice among them is part of the protocol -- measured, the
    N = 256 quench reached phi_j = 0.6515 with it against FIRE's 0.6443 from the same start.
    The result is accepted only when LAMMPS' own forces meet the paper's rule (mean residual
    force per particle < tol); otherwise FIRE finishes (and says so in the message).
    """

    newton_switch: float = 1e-6
    newton_maxiter: int = 30
    newton_lam0: float = 1e-8
    newton_max_move: float = 0.05
    newton_skin: float = 0.1
    newton_close: float = 1e-9
    newton_max_factorizations: int = 10
    newton_unjammed: bool = False

    def validate(self):
        return self._check("newton hybrid", ("newton_switch", "newton_lam0", "newton_max_move", "newton_skin",
                                             "newton_close"), ("newton_maxiter", "newton_max_factorizations"), 0)


@dataclass
class PlbfgsParams(_HybridParams):
    """`FireParams` (used where FIRE finishes or takes over) plus the preconditioned L-BFGS of
    ``minimizer="plbfgs"`` (`granshear.plbfgs.plbfgs_minimize`).

    plbfgs_mu: diagonal shift of the preconditioner (x k_v); plbfgs_grow: pairs with a gap below
    grow x D_kl enter the preconditioner (the contacts an AQS step of ~1e-4 may close);
    plbfgs_memory: L-BFGS pairs kept; plbfgs_refresh: iterations between rebuilds of the
    preconditioner at the current state (0: never); plbfgs_maxiter: iterations before FIRE takes over from the
    start state; plbfgs_max_move: largest displacement of one particle per step (mean
    diameters); plbfgs_skin: Verlet skin of the contact model; plbfgs_fire_first: the paper's FIRE
    runs this many iterations first, and its minimum is taken as it is where it converges within
    them (0: L-BFGS from the start). NOTE: FIRE to a mean force of 1e-5 or 1e-6 first, then L-BFGS,
    does NOT keep FIRE's basin at plastic events near jamming (measured N = 1000, P0 = 1e-2: the
    state at 1e-6 still slides ~1e-2 D to its minimum, and where it ends depends on the
    dynamics), so there is no such switch. Defaults measured in
    benchmarks/bench_minimisers.py (docs/minimisers.md). The result is accepted only when LAMMPS'
    own forces meet the paper's rule (mean residual force per particle < tol).
    """

    plbfgs_mu: float = 1e-3
    plbfgs_grow: float = 1e-3
    plbfgs_memory: int = 50
    plbfgs_refresh: int = 200
    plbfgs_maxiter: int = 10_000
    plbfgs_max_move: float = 0.05
    plbfgs_skin: float = 0.1
    plbfgs_fire_first: int = 0
    plbfgs_solver: str = "cholmod"

    def validate(self):
        self._check("plbfgs minimiser", ("plbfgs_mu", "plbfgs_max_move", "plbfgs_skin"),
                    ("plbfgs_memory", "plbfgs_maxiter"), 1)
        self._check("plbfgs minimiser", (), ("plbfgs_refresh", "plbfgs_fire_first"), 0)
        self._num("plbfgs_grow", lambda v: 0 <= v < self.plbfgs_skin, f"in [0, plbfgs_skin = {self.plbfgs_skin:g})")
        from .plbfgs import SOLVERS

        if self.plbfgs_solver not in SOLVERS:
            raise ValueError(f"plbfgs minimiser: plbfgs_solver must be one of {sorted(SOLVERS)}, "
                             f"got {self.plbfgs_solver!r}")
        return self


@dataclass
class SwitchParams(PlbfgsParams):
    """``minimizer="fire-plbfgs-unjammed"``: a choice of method per minimisation (AQS step).
    Unjammed -> ``minimizer="plbfgs"`` with these ``plbfgs_*`` fields (`relax_plbfgs`, its FIRE
    fallback included); otherwise the paper's FIRE with these `FireParams` fields, the very call
    ``minimizer="fire"`` makes (the same minimum, bit for bit).

    unjammed_energy: energy per particle (units k_v D^d) below which a state counts as unjammed;
    default 1e-13, the paper's unjamming threshold. unjammed_from: which state's E/N decides:
    "last_minimum" (default): the minimum this session's switch left last, when the state handed
    in is an affine image of it (an AQS or volume step since: fractional coordinates equal to 1e-9),
    else the state handed in; "start": always the state handed in (after the affine step).
    NOTE: measured (N = 128, P0 = 1e-2, 3D): an AQS step of 1e-4 from an unjammed minimum (E/N
    ~ 1e-25) gives the affine state E/N ~ 1e-7 -- the step closes the touching pairs' gaps by
    ~1e-5 D -- the same as from a jammed one (~5e-7), so by the state handed in ("start") almost
    no near-jamming AQS step counts as unjammed; the last minimum's E/N is what tells them apart.
    A step from a jammed minimum (the unjamming step itself included) is FIRE's either way, so
    the paper's basin choice is kept wherever the sample is jammed. Unjammed minima are
    degenerate: after a plbfgs step the run follows another zero-energy state than FIRE's and,
    once it re-jams, in general another basin: the averaged curves are to be certified in the
    fidelity atlas (docs/minimisers.md). The result is accepted only when LAMMPS' own forces
    meet the paper's rule (mean residual force per particle < tol); its message starts with the
    branch that ran (`switch_branch`).
    """

    unjammed_energy: float = 1e-13
    unjammed_from: str = "last_minimum"

    def validate(self):
        super().validate()
        self._num("unjammed_energy", lambda v: v > 0,
                  "> 0 (the energy per particle below which a state counts as unjammed; the paper's: 1e-13)")
        if self.unjammed_from not in UNJAMMED_FROM:
            raise ValueError(f"unjammed_from must be one of {list(UNJAMMED_FROM)} (which state's E/N decides), "
                             f"got {self.unjammed_from!r}")
        return self


#: values of `SwitchParams.unjammed_from`
UNJAMMED_FROM = ("last_minimum", "start")


#: stored-dict key prefix -> parameter class (a dict without any of them is a plain FireParams);
#: the first prefix found decides, so a subclass's own prefix comes before its parent's
_PARAM_CLASSES = {"unjammed_": SwitchParams, "newton_": NewtonParams, "plbfgs_": PlbfgsParams}
#: name of `MINIMIZERS` -> its parameter class (the other names are FireParams min_styles)
_NAMED_CLASSES = {"newton": NewtonParams, "plbfgs": PlbfgsParams, "fire-plbfgs-unjammed": SwitchParams}
#: parameters added after runs were stored without them -> the value those runs were made with
_STORED_BEFORE = {PlbfgsParams: {"plbfgs_solver": "superlu", "plbfgs_fire_first": 0}}


def stored_minimizer(d: dict) -> dict:
    """A stored ``asdict(params)`` with the keys it lacks filled in by the values it was made
    with (`_STORED_BEFORE`), e.g. a plbfgs run stored before ``plbfgs_solver`` existed ->
    "superlu", before ``plbfgs_fire_first`` -> 0: compare stored and requested minimisers
    through it (`granshear.shear.runner.stored_run`)."""
    cls = next((c for pre, c in _PARAM_CLASSES.items() if any(k.startswith(pre) for k in d)), FireParams)
    return {**_STORED_BEFORE.get(cls, {}), **d}


#: FireParams fields that only bound the effort of a plain-FIRE minimisation: a minimisation that
#: converges within a smaller budget does so identically (same iterations, bit for bit) with a
#: larger one, since LAMMPS' FIRE trajectory does not depend on its iteration limit and a fresh
#: restart follows only an unconverged attempt. A stored run may therefore be resumed with another
#: budget (`same_but_budget`); the hybrids (newton, plbfgs, cg) use maxiter to switch methods,
#: so for them it stays part of the run's identity.
BUDGET_FIELDS = ("maxiter", "restarts")


def same_but_budget(stored: dict, requested: dict) -> bool:
    """True when two stored-form minimiser dicts (`stored_minimizer`) are both plain FIRE and
    agree on everything but `BUDGET_FIELDS`."""
    plain = all(not any(k.startswith(pre) for k in d) and d.get("min_style") == "fire"
                for d in (stored, requested) for pre in _PARAM_CLASSES)
    rest = lambda d: {k: v for k, v in d.items() if k not in BUDGET_FIELDS}  # noqa: E731
    return plain and rest(stored) == rest(requested)


def record_budget_change(st, run, attrs, started: dict, requested: dict) -> dict:
    """Append to run ``run``'s ``budget_changes`` (a list in its attrs) the minimiser budget
    ``requested`` (`BUDGET_FIELDS`), from the row after its last complete one (an AQS step, a
    quench minimisation), when it is not the one in force (``started``, the run's own, or the last
    change); returns the run's attrs as they are now. The run's ``params`` keep the budget it was
    started with; each row's ``iterations`` column shows what it used."""
    log = list(attrs.get("budget_changes") or [])
    if (log[-1]["budget"] if log else started) == requested:
        return attrs
    entry = dict(from_step=int(attrs.get("last_complete_step", -1)) + 1, budget=dict(requested),
                 time=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
    st.set_run_attrs(run, budget_changes=log + [entry])
    return st.run_attrs(run)


def resolve_minimizer(minimizer=None, **fire) -> FireParams:
    """The parameters for ``minimizer`` (None = default = the paper's FIRE, a `FireParams` or
    `NewtonParams`, a name of `MINIMIZERS`, or a stored ``asdict(params)`` dict: a dict without
    newton_* keys gives a `FireParams`, so a run stored before "newton" existed resolves to
    exactly its FireParams), with fields in ``fire`` overriding (never mutates the caller's).
    NOTE: the default stays FIRE: measured in benchmarks/bench_minimisers.py, see docs/minimisers.md."""
    if minimizer is None:
        p = FireParams()
    elif isinstance(minimizer, FireParams):
        p = type(minimizer)(**asdict(minimizer))
    elif isinstance(minimizer, dict):
        cls = next((c for pre, c in _PARAM_CLASSES.items() if any(k.startswith(pre) for k in minimizer)), FireParams)
        unknown = set(minimizer) - set(cls.__dataclass_fields__)
        if unknown:
            raise TypeError(f"unknown minimiser parameter(s) {sorted(unknown)} in the stored minimiser dict")
        p = cls(**stored_minimizer(minimizer))
    elif isinstance(minimizer, str):
        if minimizer not in MINIMIZERS:
            raise ValueError(f"minimizer must be one of {sorted(MINIMIZERS)} (or a FireParams, or None), "
                             f"got {minimizer!r}")
        p = _NAMED_CLASSES.get(minimizer, lambda: FireParams(min_style=minimizer))()
    else:
        raise TypeError(f"minimizer must be a FireParams, a min_style string or None, got {type(minimizer).__name__}")
    for k, v in fire.items():
        if k not in type(p).__dataclass_fields__:
            owners = [name for name, c in _NAMED_CLASSES.items() if k in c.__dataclass_fields__]
            hint = f" ({k!r} belongs to minimizer={' or '.join(map(repr, owners))})" if owners else ""
            raise TypeError(f"unknown minimiser parameter {k!r}{hint}; known: {sorted(type(p).__dataclass_fields__)}")
        setattr(p, k, v)
    return p.validate()


def relax(session: LammpsSession, params: FireParams, halt_energy_per_particle: float = -1.0,
          cg_maxiter: Optional[int] = None) -> MinimizeResult:
    """Minimise with ``params``; for ``min_style='cg'`` a hybrid: CG capped at ``cg_maxiter``
    iterations (default max(2000, 20 N)), then FIRE from where CG stopped if it had not met the
    rule. NOTE: measured here (2D, N = 64, k_v = 1e3): LAMMPS' CG met the paper's tolerance in
    ~400 iterations on most AQS steps but stalled (line-search alpha ~ 4e-3, force stuck at
    ~1e-2) on ~1 step in 8, around plastic events; FIRE then finishes in its usual ~2000.
    Returns the combined `MinimizeResult` (iterations summed). A `NewtonParams` runs the
    newton hybrid (`relax_newton`), a `SwitchParams` FIRE or plbfgs by the start state (`relax_switch`),
    a `PlbfgsParams` the preconditioned L-BFGS (`relax_plbfgs`)."""
    if isinstance(params, SwitchParams):   # (before PlbfgsParams: it is one)
        return relax_switch(session, params, halt_energy_per_particle)
    if isinstance(params, NewtonParams):
        return relax_newton(session, params, halt_energy_per_particle)
    if isinstance(params, PlbfgsParams):
        return relax_plbfgs(session, params, halt_energy_per_particle)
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


def _cell(session: LammpsSession) -> np.ndarray:
    L, t = session.box()
    if session.d == 2:
        return np.array([[L[0], 0.0], [t[0], L[1]]])
    return np.array([[L[0], 0.0, 0.0], [t[0], L[1], 0.0], [t[1], t[2], L[2]]])


def _frac(x, cell):
    return to_fractional(x, cell)  # (elementwise: the same bits on every machine, granshear.packing)


def _predictor_bonds(session: LammpsSession, x, cell):
    """The non-rattler network (pairs; empty if it was unjammed) of the last minimum
    `relax_newton` left in ``session``, if the session's state is an affine image of it (only
    the box changed since: positions of the network's particles -- of all particles if it was
    unjammed -- equal to 1e-6 in length up to a uniform translation, a tenth of the overlaps near
    jamming; rattlers may have moved), else None. It is only the start of Newton on the true model, which LAMMPS certifies."""
    last = getattr(session, "_newton_last", None)
    if last is None or last["frac"].shape != x.shape:
        return None
    idx = np.unique(last["pairs"]) if len(last["pairs"]) else np.arange(x.shape[0])
    ds = _frac(x[idx], cell) - last["frac"][idx]
    dx = to_cartesian(ds - np.round(ds), cell)
    dx -= dx.mean(0)   # NOTE: measured, FIRE's minimum sits ~2e-6 off Newton's by a uniform translation
    return last["pairs"] if float(np.max(np.abs(dx))) < 1e-6 else None


class _Unjammed(Exception):
    """The last minimum was unjammed and newton_unjammed is off: FIRE's route."""


def _recentred(x, x0, cell):
    """``x`` translated so that the mean displacement from ``x0`` (minimum images: the
    positions may be wrapped differently) is zero: FIRE conserves the centre of mass."""
    dx = x - x0
    s = _frac(dx, cell)
    dx = to_cartesian(s - np.round(s), cell)
    return x - dx.mean(0)


def _remember(session: LammpsSession, model, cell):
    """Store the non-rattler network of the session's (minimised) state for the next predictor."""
    from . import newton as nw

    x = session.positions()
    _, _, c = model.evaluate(x)
    session._newton_last = dict(frac=_frac(x, cell), pairs=nw.network(c, session.d),
                                precond=getattr(session, "_newton_precond", None))


def relax_newton(session: LammpsSession, params: NewtonParams, halt_energy_per_particle: float = -1.0,
                 _newton=None) -> MinimizeResult:
    """The newton hybrid. (0) Predictor: if the session's state is an affine image of the last
    minimum this function left (an AQS or volume step since), Newton on that minimum's
    non-rattler network as fixed bonds (`granshear.newton.BondModel`, smooth: the
    linear-response prediction H u = -Xi d eps iterated), then Newton on the true contact model
    (`granshear.newton.newton_minimize`) to tol/2; accepted only if LAMMPS' own forces meet the
    paper's rule (mean residual force per particle < tol). Otherwise, from the start state:
    (1) LAMMPS FIRE to a mean force ``newton_switch`` (a halted, unjammed state returns as FIRE
    left it); (2) Newton on the contact model to tol/2; (3) LAMMPS certifies, or FIRE finishes
    from the Newton state (from (1) after an exception). The centre of mass is kept (FIRE
    conserves it). Every fallback is named in the message; FIRE's failure raises
    `NotConvergedError`. Iterations and evaluations count FIRE's plus Newton's (each Newton
    energy/force evaluation = 1, plus LAMMPS' certifying evaluations)."""
    from . import newton as nw

    run_newton = _newton or nw.newton_minimize
    t0 = time.perf_counter()
    p = params.validate()
    cell = _cell(session)
    x0 = session.positions()
    ev = it = 0
    notes = []

    def model():
        return nw.ContactModel(session.diameters, cell, k_v=session.k_v, skin=p.newton_skin)

    def certify(out, how):
        nonlocal ev
        ev += 1
        return _certified(session, _recentred(out.x, x0, cell), p.tol, -1.0, it, ev, t0, "newton",
                          f"{how}, {out.iterations} Newton iterations ({out.factorizations} factorisations, "
                          f"max shift {out.lam_max:.1e})", notes, out.mean_force)

    def newton(m, x):
        # NOTE: the last factorisation (this call's or the last minimum's) preconditions CG: in
        # the elastic branch a step then needs no factorisation at all
        nonlocal ev, it
        out = run_newton(m, x, ftol=0.5 * p.tol, max_iter=p.newton_maxiter, max_move=p.newton_max_move,
                         lam0=p.newton_lam0, max_factorizations=p.newton_max_factorizations,
                         unjammed_gn=p.newton_unjammed,
                         precond=getattr(session, "_newton_precond", None))
        if getattr(out, "precond", None) is not None:
            session._newton_precond = out.precond
        ev += out.evaluations
        it += out.iterations
        return out

    # (0) predictor from the last minimum's network
    bonds = _predictor_bonds(session, x0, cell) if p.newton_maxiter > 0 else None
    if bonds is not None:
        try:
            if len(bonds):
                ob = newton(nw.BondModel(session.diameters, cell, bonds, k_v=session.k_v), x0)
                how = f"from the linear-response predictor ({ob.iterations} bonded Newton iterations)"
            elif p.newton_unjammed:   # the last minimum was unjammed: Gauss-Newton from the start state
                ob, how = nw.NewtonOutcome(x0, True, 0, 0, 0, "", 0.0, 0.0), "from the start (last minimum unjammed)"
            else:
                raise _Unjammed()
            m = model()
            out = newton(m, ob.x)
            if out.converged:
                r = certify(out, how)
                if r is not None:
                    _remember(session, m, cell)
                    return r
            else:
                notes.append(f"predictor + newton stopped at mean force {out.mean_force:.1e} ({out.reason})")
            if out.mean_force < p.newton_close:
                # NOTE: measured (N = 256, P0 = 1e-2): Newton stalls at mean force ~5e-11 where a
                # contact of the minimum has ~zero overlap (the network flips as it opens); the
                # state already is the minimum to ~1e-10 in position, so FIRE finishes from it.
                session.set_positions(_recentred(out.x, x0, cell))
                r2 = session.minimize(p.fire(), halt_energy_per_particle=halt_energy_per_particle)
                return _combined(r2, it, ev, t0, notes, "FIRE finishes from the Newton state", session, model(),
                                 cell)
        except _Unjammed:
            pass
        except Exception as exc:  # the model must never take the run down
            notes.append(f"predictor raised {type(exc).__name__}: {exc}")
        # NOTE: far from converged (a plastic event or unjamming): the paper's FIRE from the start
        # state, so that FIRE chooses the new basin exactly as it would have.
        session.set_positions(x0)
    # (1) FIRE to newton_switch
    r1 = session.minimize(p.fire(tol=max(p.newton_switch, p.tol)), halt_energy_per_particle=halt_energy_per_particle,
                          raise_on_failure=False)
    ev += r1.evaluations
    it += r1.iterations
    if r1.status == "halted_low_energy" or (r1.converged and r1.mean_force < p.tol):
        r1.iterations, r1.evaluations, r1.wall_time = it, ev, time.perf_counter() - t0
        if notes:
            r1.message = f"{'; '.join(notes)}; FIRE: {r1.message}"
        if r1.converged and r1.status == "converged":
            _remember(session, model(), cell)
        return r1
    x1 = session.positions()
    if r1.converged and p.newton_maxiter > 0:
        try:
            m = model()
            out = newton(m, x1)
            if out.converged:
                r = certify(out, f"after {r1.iterations} FIRE iterations to {p.newton_switch:.0e}")
                if r is not None:
                    _remember(session, m, cell)
                    return r
            else:
                # NOTE: Newton never goes uphill, so its state is in the basin FIRE was in and
                # closer to the minimum: FIRE finishes from it.
                notes.append(f"newton phase stopped after {out.iterations} iterations ({out.reason})")
                session.set_positions(_recentred(out.x, x0, cell))
        except Exception as exc:  # the model must never take the run down: FIRE finishes
            notes.append(f"newton phase raised {type(exc).__name__}: {exc}")
            session.set_positions(x1)
    elif not r1.converged:
        notes.append(f"first FIRE phase stopped on '{r1.stop_reason}' at mean force {r1.mean_force:.2e}")
    r2 = session.minimize(p.fire(), halt_energy_per_particle=halt_energy_per_particle)
    return _combined(r2, it, ev, t0, notes, "fell back to FIRE", session, model(), cell)


def _combined(r2, it, ev, t0, notes, how, session, model, cell):
    _fire_finished(r2, it, ev, t0, notes, how)
    if r2.status == "converged":
        _remember(session, model, cell)
    return r2


def _fire_finished(r2: MinimizeResult, it: int, ev: int, t0: float, notes: list, how: str) -> MinimizeResult:
    """FIRE's result ``r2`` with the iterations/evaluations spent before it added, the whole
    wall time, and the notes and ``how`` FIRE came to finish in its message."""
    r2.iterations += it
    r2.evaluations += ev
    r2.wall_time = time.perf_counter() - t0
    r2.message = f"{'; '.join(notes)}; {how}: {r2.message}"
    return r2


def _certified(session: LammpsSession, x, tol: float, halt: float, it: int, ev: int, t0: float, method: str,
               how: str, notes: list, model_force: float) -> Optional[MinimizeResult]:
    """Set ``x`` in the session and accept it if LAMMPS' own forces meet the paper's rule (mean
    residual force per particle < tol), or, with ``halt`` > 0, if its E/N < halt (status
    "halted_low_energy", as FIRE's early stop); else None, with the reason added to ``notes``."""
    session.set_positions(x)
    obs = session.observables()
    status = ("converged" if obs["mean_force"] < tol else
              "halted_low_energy" if halt > 0 and obs["energy_per_particle"] < halt else None)
    if status is None:
        notes.append(f"{method} converged in its model (mean force {model_force:.2e}) but LAMMPS measured "
                     f"{obs['mean_force']:.2e} >= tol")
        return None
    return MinimizeResult(
        converged=True, status=status,
        message=(f"{status}: mean residual force {obs['mean_force']:.3e} (tol {tol:.1e}, LAMMPS) {how}"
                 + (f" [{'; '.join(notes)}]" if notes else "")),
        iterations=it, evaluations=ev, restarts=0, mean_force=obs["mean_force"], max_force=obs["max_force"],
        energy_per_particle=obs["energy_per_particle"], tol=tol, stop_reason=method,
        wall_time=time.perf_counter() - t0)


def relax_plbfgs(session: LammpsSession, params: PlbfgsParams, halt_energy_per_particle: float = -1.0,
                 _minimize=None) -> MinimizeResult:
    """``minimizer="plbfgs"``: preconditioned L-BFGS on the contact model
    (`granshear.plbfgs.plbfgs_minimize`) from the session's state to a model mean force tol/2
    (or E/N < ``halt_energy_per_particle`` where that is > 0), accepted only if LAMMPS' own forces
    meet the paper's rule. Otherwise: FIRE finishes from the L-BFGS state if L-BFGS converged in
    its model (it is at that minimum), or the paper's FIRE runs from the START state if L-BFGS
    failed (iteration budget, no descent step, an exception): FIRE then chooses the basin exactly
    as the paper's run. Every fallback is named in the message; FIRE's failure raises
    `NotConvergedError`. Evaluations = L-BFGS' energy/force evaluations + LAMMPS' (certificate,
    FIRE). The centre of mass is kept (FIRE conserves it)."""
    from . import newton as nw
    from . import plbfgs as pl

    run = _minimize or pl.plbfgs_minimize
    t0 = time.perf_counter()
    p = params.validate()
    cell = _cell(session)
    x0 = session.positions()
    notes: list = []
    ev = it = 0
    x1 = x0
    if p.plbfgs_fire_first > 0:
        r1 = session.minimize(p.fire(maxiter=p.plbfgs_fire_first, restarts=0),
                              halt_energy_per_particle=halt_energy_per_particle, raise_on_failure=False)
        if r1.status == "halted_low_energy" or (r1.converged and r1.mean_force < p.tol):
            # the paper's FIRE, uninterrupted: exactly its minimum (or its early stop)
            r1.wall_time = time.perf_counter() - t0
            return r1
        ev, it, x1 = r1.evaluations, r1.iterations, session.positions()
        notes.append(f"FIRE's first {r1.iterations} iterations reached mean force {r1.mean_force:.1e}")
    try:
        m = nw.ContactModel(session.diameters, cell, k_v=session.k_v, skin=p.plbfgs_skin)
        out = run(m, x1, ftol=0.5 * p.tol, memory=p.plbfgs_memory, mu=p.plbfgs_mu, grow=p.plbfgs_grow,
                  max_iter=p.plbfgs_maxiter, max_move=p.plbfgs_max_move, halt_energy=halt_energy_per_particle,
                  refresh=p.plbfgs_refresh, precond=getattr(session, "_plbfgs_precond", None),
                  solver=p.plbfgs_solver)
        # NOTE: the factorisation outlives the call (AQS steps in a row): measured at P0 = 10,
        # N = 1000 a step needs ~30-60 iterations, and a fresh factorisation costs ~1000 FIRE iterations
        session._plbfgs_precond = out.precond if out.precond and out.precond[0].shape[0] == x0.size else None
        ev, it = ev + out.evaluations + 1, it + out.iterations
        if out.converged:
            r = _certified(session, _recentred(out.x, x0, cell), p.tol, halt_energy_per_particle, it, ev, t0,
                           "plbfgs", f"after {out.iterations} preconditioned L-BFGS iterations ({out.reason})",
                           notes, out.mean_force)
            if r is not None:
                return r
            r2 = session.minimize(p.fire(), halt_energy_per_particle=halt_energy_per_particle)
            return _fire_finished(r2, it, ev, t0, notes, "FIRE finishes from the L-BFGS state")
        notes.append(f"plbfgs stopped after {out.iterations} iterations at mean force {out.mean_force:.1e} "
                     f"({out.reason})")
    except Exception as exc:  # the model must never take the run down
        notes.append(f"plbfgs raised {type(exc).__name__}: {exc}")
    session.set_positions(x0)
    r2 = session.minimize(p.fire(), halt_energy_per_particle=halt_energy_per_particle)
    return _fire_finished(r2, it, ev, t0, notes, "the paper's FIRE from the start state")


#: how `relax_switch` begins its result's message: ``SWITCH_TAG + "fire"`` or ``+ "plbfgs"``, then ":"
SWITCH_TAG = "fire-plbfgs-unjammed -> "


def switch_branch(result: MinimizeResult) -> Optional[str]:
    """Which branch `relax_switch` took for ``result``: "fire" (start E/N >= unjammed_energy: the
    paper's FIRE) or "plbfgs" (below it; ``result.stop_reason == "plbfgs"`` where L-BFGS itself
    finished, else its FIRE fallback did, as its message says); None for a result of another
    minimiser."""
    msg = result.message or ""
    if not msg.startswith(SWITCH_TAG):
        return None
    branch = msg[len(SWITCH_TAG):].split(" ", 1)[0].rstrip(":")
    return branch if branch in ("fire", "plbfgs") else None


def relax_switch(session: LammpsSession, params: SwitchParams, halt_energy_per_particle: float = -1.0,
                 _minimize=None) -> MinimizeResult:
    """``minimizer="fire-plbfgs-unjammed"``. The deciding E/N (`SwitchParams.unjammed_from`: the
    last minimum this function left in ``session`` if the state handed in is an affine image of
    it, else the state handed in) at or above ``params.unjammed_energy`` -> the paper's FIRE, the
    very call ``minimizer="fire"`` makes (same FireParams, same early stop): the same minimum bit
    for bit; below it -> `relax_plbfgs` with the params' plbfgs_* settings (``_minimize``: its test
    hook). Either way the paper's rule decides (mean residual force per particle < tol, measured
    by LAMMPS) and a failure raises `NotConvergedError`. The result's message starts with
    ``SWITCH_TAG`` + the branch and the energy that decided (`switch_branch` reads it); wall_time
    includes the decision.

    NOTE: nothing here may touch LAMMPS before FIRE runs: measured, one ``run 0`` (what
    ``session.observables()`` does) between the affine step and FIRE changes FIRE's iterations
    (6155 -> 6149 on an N = 128 step: a setup re-wraps the triclinic box's coordinates through
    fractional ones, which moved the last bit of 10 of its 384 coordinates, by <= 1.8e-15, and of
    5 more at a second ``run 0``). So the state handed in is read only
    (positions, box), and its E/N comes from the contact model (`granshear.newton.ContactModel`,
    the same law as LAMMPS' to rounding); a model that cannot be built (a box thinner than
    twice the cut-off) counts as jammed (FIRE). The memory of the last minimum lives in the
    session; a run that opens a fresh session on a minimum (its start, every checkpoint, a resume)
    notes it (`note_minimum`, `granshear.shear.runner.open_session`), so that the decision does not
    depend on where checkpoints fall. Without such a note (a session opened elsewhere), and for a
    step across a tilt flip (fractional coordinates change), the state handed in decides."""
    t0 = time.perf_counter()
    p = params.validate()
    e_last = _last_minimum_energy(session) if p.unjammed_from == "last_minimum" else None
    if e_last is None:
        e, what = _start_energy(session, p.plbfgs_skin), "start E/N"
    else:
        e, what = e_last, "last minimum's E/N"
    if e < p.unjammed_energy:
        r = relax_plbfgs(session, p, halt_energy_per_particle, _minimize=_minimize)
        branch, rel = "plbfgs", "<"
    else:   # (also a non-finite E/N: FIRE's)
        # NOTE: the factorisation relax_plbfgs keeps for the next step belongs to a state this
        # FIRE step moves away from: dropped, so that a plbfgs step starts from its own state's
        session._plbfgs_precond = None
        r = session.minimize(p.fire(), halt_energy_per_particle=halt_energy_per_particle)
        branch, rel = "fire", ">=" if math.isfinite(e) else "(no model):"
    note_minimum(session, r.energy_per_particle)
    r.message = f"{SWITCH_TAG}{branch}: {what} {e:.3e} {rel} unjammed_energy {p.unjammed_energy:.1e}; {r.message}"
    r.wall_time = time.perf_counter() - t0
    return r


def _start_energy(session: LammpsSession, skin: float) -> float:
    """E/N of the session's state from the contact model (positions and box read, nothing
    evaluated in LAMMPS); NaN where the model cannot be built."""
    from . import newton as nw

    try:
        U, _ = nw.ContactModel(session.diameters, _cell(session), k_v=session.k_v, skin=skin).energy_forces(
            session.positions())
    except ValueError:   # (a box too small for the model)
        return math.nan
    return float(U) / session.n


def note_minimum(session: LammpsSession, energy_per_particle: float):
    """Tell `relax_switch` that the session's current state is a minimum with this E/N (LAMMPS'),
    e.g. the start or a checkpoint a run opens a fresh session on, or the accepted state an
    adaptive step goes back to: the next step from it (an affine image) is then decided by it.
    `relax_switch` notes every minimum it leaves itself; reads positions and box only."""
    session._switch_last = dict(frac=_frac(session.positions(), _cell(session)), epa=float(energy_per_particle))


def _last_minimum_energy(session: LammpsSession) -> Optional[float]:
    """E/N of the minimum `relax_switch` left last in ``session`` if the session's state is an
    affine image of it (only the box changed since: fractional coordinates equal to 1e-9, modulo
    periodic images), else None."""
    last = getattr(session, "_switch_last", None)
    x = session.positions()
    if last is None or last["frac"].shape != x.shape:
        return None
    ds = _frac(x, _cell(session)) - last["frac"]
    return last["epa"] if float(np.max(np.abs(ds - np.round(ds)), initial=0.0)) < 1e-9 else None
