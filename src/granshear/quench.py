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

Checkpoints (``checkpoint_every``, opt-in; `quench` with ``store=``): the protocol runs as a
state machine, one minimisation per pass, so that every K-th minimisation can be stored with
the protocol's state and resumed exactly (docs/reliability.md, "The quench: opt-in checkpoints").
"""
from __future__ import annotations

import copy
import json
import math
import time
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from .contacts import coordination
from .lammps_runtime import FireParams, LammpsSession, NotConvergedError
from .minimizers import BUDGET_FIELDS, record_budget_change, relax as relax_min, resolve_minimizer, same_but_budget
from .packing import Packing, require_distinct_positions
from .provenance import provenance, to_jsonable
from .store import replaces_on_overwrite
from .validate import DPHI_MAX, E_JAM_MAX, check_bool, check_choice, check_int, check_range

__all__ = ["QuenchProtocol", "QuenchResult", "quench", "store_quench"]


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
    #: minimisations between checkpoints (None: none, one LAMMPS instance throughout)
    checkpoint_every: Optional[int] = None

    def validate(self):
        check_range("e_jam", self.e_jam, 0, E_JAM_MAX, lo_open=True, why="jammed if E/N > e_jam")
        for name in ("dphi0", "dphi_min", "dphi_p"):
            check_range(name, getattr(self, name), 0, DPHI_MAX, lo_open=True, hi_open=True,
                        why="a packing-fraction step")
        check_range("k_v", self.k_v, 0, lo_open=True, why="contact stiffness")
        if self.dphi_min >= self.dphi0:
            raise ValueError(f"dphi_min ({self.dphi_min}) must be smaller than dphi0 ({self.dphi0})")
        check_range("p_rtol", self.p_rtol, 0, 1, lo_open=True, hi_open=True, allow_none=True)
        check_int("max_refine", self.max_refine, 0, why="bisections onto P0")
        check_int("max_steps", self.max_steps, 1)
        check_bool("early_unjammed_stop", self.early_unjammed_stop)
        check_choice("pair", self.pair, ("types", "lepton"))
        ce = self.checkpoint_every
        if ce is not None and (isinstance(ce, bool) or not isinstance(ce, (int, np.integer)) or ce < 1):
            raise ValueError(f"checkpoint_every (minimisations between checkpoints) must be None or an integer "
                             f">= 1, got {ce!r}")
        self.fire.validate()
        return self


#: protocol fields recorded in a quench's params only when set (so stored quenches keep their identity)
OPTIONAL_FIELDS = ("checkpoint_every",)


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
    #: a quench continued from a shared jamming search (``search=``): where it was stored, its
    #: wall time (part of ``wall_time``) and minimisations (part of ``n_minimizations``); else None
    jamming_search: Optional[dict] = None

    def summary(self) -> dict:
        keys = ("phi_j", "phi0", "p0", "pressure", "pressure_jammed", "energy_per_particle", "z", "z_nonrattler",
                "n_rattlers", "z_jammed", "z_nonrattler_jammed", "converged", "message", "n_minimizations",
                "iterations", "wall_time")
        out = {k: getattr(self, k) for k in keys}
        if self.jamming_search is not None:
            out["jamming_search"] = dict(self.jamming_search)
        return out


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


#: columns of the quench's step log (one row per minimisation)
LOG_KEYS = ("phase", "phi", "dphi", "jammed", "energy_per_particle", "pressure", "iterations", "mean_force", "status")
#: info key of a checkpoint packing that holds the protocol's state (stripped before a session opens from it)
STATE_KEY = "quench_state"
#: info key of a search's hand-over packing that holds the LAMMPS session's memory state
#: (`LammpsSession.memory_state`: the atom order in memory, the step counter)
MEMORY_KEY = "session_memory"
#: the packings a checkpoint stores beside "checkpoint" (labels in the run), by state name
AUX_PACKINGS = dict(jammed="jammed", prev="checkpoint_prev", lo="checkpoint_lo", best="checkpoint_best")


#: protocol fields only the compression to P0 uses (steps 3-4): one jamming search
#: (`granshear.jamming_search`) serves any value of them
COMPRESSION_FIELDS = ("dphi_p", "p_rtol", "max_refine")


def _normal(x):
    return json.loads(json.dumps(to_jsonable(x), sort_keys=True))


def fire_differences(stored: dict, requested: dict) -> list:
    """The keys in which two quench (or jamming-search) parameter dicts differ, the FIRE
    iteration budget (`granshear.minimizers.BUDGET_FIELDS`: ``maxiter``, ``restarts``) aside:
    a minimisation that converges within a smaller budget is bit for bit the same with a larger
    one, so a stored quench may be resumed, or a search continued, with another budget. A
    difference inside ``fire`` is named ``fire.<field>``."""
    old, new = _normal(stored), _normal(requested)
    diff = sorted(k for k in (set(old) | set(new)) - {"fire"} if old.get(k) != new.get(k))
    fo, fn = old.get("fire"), new.get("fire")
    if fo != fn:
        if not (isinstance(fo, dict) and isinstance(fn, dict)):
            diff.append("fire")
        elif not same_but_budget(fo, fn):
            diff += [f"fire.{k}" for k in sorted(set(fo) | set(fn)) if fo.get(k) != fn.get(k)
                     and k not in BUDGET_FIELDS] or ["fire"]
    return diff


def fire_budget(params: dict) -> dict:
    """The FIRE iteration budget (`BUDGET_FIELDS`) of a quench's (or search's) parameters."""
    f = _normal(params).get("fire") or {}
    return {k: f.get(k) for k in BUDGET_FIELDS}


def require_stored(store, run: str, params: dict, kind: str) -> dict:
    """Refuse to go on with run ``run`` of ``store`` made otherwise than ``params``: FileExistsError
    naming both kinds, ValueError naming the parameters that differ (`Store.require_params` for all
    but ``fire``, then `fire_differences` on it: the FIRE budget may differ). Returns the run's attrs."""
    a = store.require_params(run, params, kind=kind, ignore=("fire",))
    diff = fire_differences({"fire": a["params"].get("fire")}, {"fire": _normal(params).get("fire")})
    if diff:
        raise ValueError(f"{store.path}: run '{run}' was made with other parameters (differ: {diff}; stored "
                         f"{_values(a['params'], diff)}, requested {_values(params, diff)}); "
                         "use another store or remove/overwrite it")
    return a


def _values(params: dict, keys: list) -> dict:
    """The values of ``keys`` (`fire_differences`' names: ``fire.<field>`` inside ``fire``)."""
    d = _normal(params)
    return {k: (d.get("fire") or {}).get(k[5:]) if k.startswith("fire.") else d.get(k) for k in keys}


def check_search(search, packing: Packing, params: dict):
    """Refuse a search made from another start than ``packing`` or with another protocol than a
    quench's ``params``: ValueError naming what differs."""
    # (duck-typed: granshear.jamming_search imports this module, not the other way round)
    if type(search).__name__ != "JammingSearch" or not all(hasattr(search, k) for k in ("start", "params")):
        raise TypeError(f"search must be a granshear.jamming_search.JammingSearch, got {type(search).__name__}")
    s0 = search.start
    if not (s0.n == packing.n and s0.d == packing.d and np.array_equal(s0.positions, packing.positions)
            and np.array_equal(s0.diameters, packing.diameters) and np.array_equal(s0.box, packing.box)
            and np.array_equal(s0.tilt, packing.tilt)):
        raise ValueError("search: the jamming search was made from another start packing than this quench's "
                         "(differ: ['start'])")
    want = _normal({k: v for k, v in params.items() if k != "p0" and k not in COMPRESSION_FIELDS})
    have = _normal(search.params)
    diff = fire_differences(have, want)  # (the FIRE budget aside: the quench goes on with its own)
    if diff:
        raise ValueError(f"search: the jamming search was made with another protocol (differ: {diff}; search "
                         f"{_values(have, diff)}, quench {_values(want, diff)})")


@replaces_on_overwrite
def quench(packing: Packing, p0: float, protocol: Optional[QuenchProtocol] = None, progress: bool = False,
           log_path=None, *, store=None, run: str = "quench", resume: bool = False, overwrite: bool = False,
           search=None, **kw) -> QuenchResult:
    """Quench ``packing`` to jamming (phi_j), then compress it to pressure ``p0``.

    Parameters: ``p0`` > 0 in units k_v/D^d (paper: 1e-2 near jamming, 10 over-compressed);
    protocol fields (``e_jam``, ``dphi0``, ``dphi_min``, ``dphi_p``, ``p_rtol``, ``k_v``,
    ``pair``, ``checkpoint_every``, ...), ``minimizer`` (a name of
    `granshear.minimizers.MINIMIZERS`; every minimisation goes through
    `granshear.minimizers.relax`) and FIRE fields (``tol``, ``dt``, ``tmax``, ``min_style``,
    ``maxiter``) as keywords. Raises `NotConvergedError` if any minimisation fails (never
    accepted silently).

    Store and resume: with ``store`` (a `granshear.store.Store`) the quench is stored as run
    ``run`` (created at the start: params, the start packing; finished at the end: the step
    log, the jammed and P0 packings and the result, as `store_quench` writes them). With
    ``checkpoint_every`` = K every K-th minimisation is a checkpoint: the log so far, the current
    packing with the protocol's state and the packings it needs again (the jammed state, the
    bracketing states of the refinement) in one transaction, AND a fresh LAMMPS instance opened
    from that packing, exactly what a resume does, so that a resumed quench is the same quench
    bit for bit (`granshear.shear.checkpoints` explains why). ``resume=True`` continues an
    unfinished stored run from its last checkpoint (its parameters and start must be these:
    ValueError naming what differs), or starts it again when it has none; ``overwrite=True``
    replaces a stored run. The interval is part of the quench's identity (recorded only when
    set, so quenches stored without it keep theirs).

    Shared jamming search: ``search``, a `granshear.jamming_search.JammingSearch` of this start
    made with this protocol (ValueError naming what differs), is taken over instead of made
    again: the quench goes on from its hand-over to ``p0`` and is bit for bit the quench that
    makes its own search (its log, minimisations and iterations include the search's; its
    ``wall_time`` too, ``jamming_search`` saying which part was taken over).
    """
    if not isinstance(packing, Packing):
        raise TypeError(f"packing must be a granshear.Packing, got {type(packing).__name__}")
    if not (isinstance(p0, (int, float, np.floating)) and p0 > 0 and math.isfinite(p0)):
        raise ValueError(f"p0 (target pressure) must be a finite number > 0, got {p0!r}")
    proto = _protocol(protocol, dict(kw))
    require_distinct_positions(packing, "the quench's start packing")  # (before a run is created)
    params = quench_params(proto, p0)
    if search is not None:
        check_search(search, packing, params)
    t0 = time.perf_counter()
    state, aux, log = _begin(store, run, packing, params, resume, overwrite, search=search)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(desc="quench", unit=" minimisations", leave=False, initial=state["n_min"])
    held = [_open_session(packing, aux, proto, log_path)]  # (the session now open: a checkpoint replaces it)
    try:
        final, epa = _run(held, p0, proto, state, aux, log, bar, log_path,
                          lambda ck: _checkpoint(store, run, ck, aux, log, t0, state))
    finally:
        held[0].close()
        if bar is not None:
            bar.close()
    pj = aux["jammed"]
    cz = coordination(final)
    cj = coordination(pj)
    wall = state["wall"] + time.perf_counter() - t0
    conv = dict(n_minimizations=state["n_min"], iterations=state["iters"], tol=proto.fire.tol,
                max_mean_force=float(np.max([m for m, st in zip(log["mean_force"], log["status"])
                                             if st == "converged"] or [0.0])))
    final.info.update(phi_j=state["phi_j"], p0=float(p0), pressure=state["P"])
    res = QuenchResult(
        packing=final, packing_jammed=pj, phi_j=float(state["phi_j"]), phi0=float(final.phi), p0=float(p0),
        pressure=float(state["P"]), pressure_jammed=float(state["P_j"]), energy_per_particle=float(epa),
        z=cz["z"], z_nonrattler=cz["z_nonrattler"], n_rattlers=cz["n_rattlers"], z_jammed=cj["z"],
        z_nonrattler_jammed=cj["z_nonrattler"], converged=True, message=state["message"],
        n_minimizations=state["n_min"], iterations=state["iters"], wall_time=wall,
        log={k: np.asarray(v) for k, v in log.items()}, params=params,
        provenance=provenance(params=params, seed=packing.info.get("seed"), wall_time=wall, convergence=conv))
    if search is not None:  # (what this quench took over, made once for every P0 of its start)
        res.jamming_search = dict(search.source, wall_time=search.wall_time, n_minimizations=search.n_minimizations,
                                  iterations=search.iterations)
        res.provenance["jamming_search"] = dict(res.jamming_search)
    if store is not None:
        rows = {k: v[state["rows_stored"]:] for k, v in res.log.items()}
        store.append_log(run, _storable(rows))
        store.set_run_attrs(run, provenance=res.provenance)
        store.finish_run(run, res.summary(), snapshots={"start": packing, "jammed": pj, "p0": final})
    return res


def _run(held, p0, proto, state, aux, log, bar, log_path, checkpoint, until=None):
    """The protocol (module docstring, steps 1-4) as a state machine over ``state`` (JSON-able)
    and ``aux`` (packings): at most one minimisation per pass, so that a checkpoint after any of
    them is a point it can go on from. ``held[0]``: the LAMMPS session. Returns the P0 packing
    and its energy per particle; with ``until="compress"`` (None, None) where the compression to
    P0 begins, the session left as it is (`granshear.jamming_search`)."""
    s = held[0]
    tol_p = None if proto.p_rtol is None else proto.p_rtol * p0
    every = proto.checkpoint_every

    def relax(phase, dphi):
        halt = proto.e_jam if (proto.early_unjammed_stop and phase == "jam") else -1.0
        r = relax_min(s, proto.fire, halt)
        state["n_min"] += 1
        state["iters"] += r.iterations
        P = s.pressure()
        jam = r.energy_per_particle > proto.e_jam
        for k, v in (("phase", phase), ("phi", s.phi()), ("dphi", dphi), ("jammed", jam),
                     ("energy_per_particle", r.energy_per_particle), ("pressure", P),
                     ("iterations", r.iterations), ("mean_force", r.mean_force), ("status", r.status)):
            log[k].append(v)
        if bar is not None:
            bar.update(1)
            bar.set_postfix(phi=f"{s.phi():.6f}", dphi=f"{dphi:.1e}", P=f"{P:.2e}")
        return bool(jam), float(P)

    while True:
        stage = state["stage"]
        n_before = state["n_min"]
        if stage == "start":  # --- 1-2: find phi_j
            state["jam"], state["P"] = relax("jam", 0.0)
            state.update(dphi=proto.dphi0, stage="jam")
        elif stage == "jam":
            jam, dphi = state["jam"], state["dphi"]
            if dphi < proto.dphi_min and jam:
                state.update(phi_j=s.phi(), P_j=s.pressure(), stage="compress")
                aux["jammed"] = s.packing(stage="jammed")
                if until == "compress":
                    return None, None
                continue
            state["steps"] += 1
            if state["steps"] > proto.max_steps:
                raise NotConvergedError(f"quench did not find phi_j within max_steps={proto.max_steps} "
                                        f"(phi = {s.phi():.6f}, dphi = {dphi:.2e})")
            phi = s.phi()
            target = phi - dphi if jam else phi + dphi
            if not (0 < target < 1):
                raise ValueError(f"quench stepped to phi = {target:.6g}, outside (0, 1): the packing counted as "
                                 f"{'jammed' if jam else 'unjammed'} at every phi tried (jammed <=> E/N > e_jam = "
                                 f"{proto.e_jam:g}; steps dphi0 = {proto.dphi0:g}): check e_jam and dphi0")
            s.set_phi(target)
            new_jam, state["P"] = relax("jam", dphi)
            if new_jam != jam:
                state["dphi"] = dphi / 2.0
            state["jam"] = new_jam
        elif stage == "compress":  # --- 3: compress to P0
            P = state["P"]
            if not P < p0:
                if tol_p is not None and abs(P - p0) > tol_p and "prev" in aux:
                    # --- 4: refinement by bisection in phi (each trial from the state below P0)
                    aux["lo"], aux["best"] = aux.pop("prev"), s.packing()
                    state.update(stage="refine", lo_phi=state.pop("prev_phi"), lo_P=state.pop("prev_P"),
                                 hi_phi=s.phi(), hi_P=P, best_err=abs(P - p0), best_P=P, refined=0)
                else:
                    state["stage"] = "end"
                continue
            state["steps"] += 1
            if state["steps"] > proto.max_steps:
                raise NotConvergedError(f"compression to P0={p0} exceeded max_steps={proto.max_steps} (P={P:.3e})")
            aux["prev"] = s.packing()
            state.update(prev_phi=s.phi(), prev_P=P)
            if s.phi() + proto.dphi_p >= 0.999:
                raise ValueError(f"p0 = {p0:g} is unreachable for this model: P = {P:.4g} at phi = {s.phi():.4f} "
                                 f"(k_v = {proto.k_v:g}; P grows ~ k_v (phi - phi_j)/3): choose a smaller p0")
            s.set_phi(s.phi() + proto.dphi_p)
            _, state["P"] = relax("compress", proto.dphi_p)
        elif stage == "refine":
            if state["refined"] >= proto.max_refine:
                state["stage"] = "refine_end"
                continue
            lo_phi = state["lo_phi"]
            mid = 0.5 * (lo_phi + state["hi_phi"])
            s.load(aux["lo"])
            s.set_phi(mid)
            _, Pm = relax("refine", mid - lo_phi)
            state["refined"] += 1
            if abs(Pm - p0) < state["best_err"]:
                aux["best"] = s.packing()
                state.update(best_err=abs(Pm - p0), best_P=Pm)
            if abs(Pm - p0) <= tol_p:
                state["stage"] = "refine_end"
            elif Pm < p0:
                aux["lo"] = s.packing()
                state.update(lo_phi=mid, lo_P=Pm)
            else:
                state.update(hi_phi=mid, hi_P=Pm)
        elif stage == "refine_end":
            if state["best_err"] > tol_p:
                state["message"] = (f"refinement reached P = {state['best_P']:.4e}, outside p_rtol={proto.p_rtol} "
                                    f"of P0={p0} after {proto.max_refine} bisections (P jumps as contacts form); "
                                    "stored as reached")
            s.load(aux["best"])
            s._evaluate()
            state.update(P=s.pressure(), stage="end")
        else:  # "end"
            return s.packing(stage="quenched", p0=float(p0)), s.energy_per_particle()
        if every is not None and state["n_min"] != n_before and state["n_min"] % every == 0:
            # NOTE (exact resume): the quench itself goes on from a fresh LAMMPS instance opened
            # from the checkpoint packing, as a resume does (granshear.shear.checkpoints)
            ck = s.packing()
            checkpoint(ck)
            s.close()
            s = held[0] = LammpsSession(ck, k_v=proto.k_v, pair=proto.pair, log=log_path, log_append=True)
            s._evaluate()  # (a fresh instance has no virial tallied yet: P_j may be read next)


def _begin(store, run, packing, params, resume, overwrite, kind="quench", search=None):
    """The state a quench starts from: fresh, or an unfinished stored run's last checkpoint
    (``aux`` then holds its packings, "checkpoint" among them; ``log`` its stored rows). A
    fresh quench with ``search`` (a `granshear.jamming_search.JammingSearch`) starts from its
    hand-over instead, as from a checkpoint whose rows are not stored yet."""
    state = dict(stage="start", jam=False, dphi=0.0, steps=0, P=0.0, n_min=0, iters=0, wall=0.0,
                 phi_j=None, P_j=None, message="converged", rows_stored=0)
    log = {k: [] for k in LOG_KEYS}
    if store is not None and store.has_run(run) and not overwrite:
        if not resume:
            store.create_run(run, kind, params)  # (FileExistsError naming the run and how to go on)
        a = require_stored(store, run, params, kind)  # (the FIRE budget may differ: recorded below)
        if a.get("complete"):
            raise ValueError(f"{store.path}: run '{run}' is a complete {kind}: nothing to resume (read it with "
                             f"Store.run_attrs('{run}')['result'], or pass overwrite=True to make it again)")
        labels = store.run_packings(run)
        if "start" in labels:
            s0 = store.read_run_packing(run, "start")
            if not (s0.n == packing.n and s0.d == packing.d and np.array_equal(s0.positions, packing.positions)
                    and np.array_equal(s0.diameters, packing.diameters) and np.array_equal(s0.box, packing.box)):
                raise ValueError(f"{store.path}: run '{run}' was started from another packing than this one "
                                 "(differ: ['start']); use another run name or overwrite=True")
        if "checkpoint" in labels:
            ck = store.read_run_packing(run, "checkpoint")
            state = dict(ck.info[STATE_KEY])
            aux = {"checkpoint": ck}
            for name in state["aux"]:
                aux[name] = store.read_run_packing(run, AUX_PACKINGS[name])
            stored = store.read_log(run)
            log = {k: [v.decode() if isinstance(v, bytes) else v for v in stored[k].tolist()] for k in LOG_KEYS}
            if len(log["phase"]) != state["n_min"]:
                raise RuntimeError(f"{store.path}: run '{run}': its log holds {len(log['phase'])} minimisations, "
                                   f"its checkpoint {state['n_min']}: the store is inconsistent; make the quench "
                                   "again with overwrite=True")
            state.pop("aux")
            state["rows_stored"] = state["n_min"]
            store.resume_run(run)
            # (another FIRE budget from here on: its minimisations converge as they would have, the
            # one that ran out of the old budget may now converge; the run's params keep the old)
            record_budget_change(store, run, a, fire_budget(a["params"]), fire_budget(params))
            return state, aux, log
    # (fresh, replacing a stored run with overwrite=True, or an unfinished one without a checkpoint:
    # made again from its start)
    if store is not None:
        store.create_run(run, kind, params, overwrite=True)
        store.append_log(run, {}, snapshots={"start": packing})
    if search is None:
        return state, {}, log
    state = dict(search.state, rows_stored=0)
    state.pop("aux")
    log = {k: list(v.tolist()) for k, v in search.log.items()}
    return state, {"checkpoint": search.handover, "jammed": search.packing_jammed}, log


def _checkpoint(store, run, ck, aux, log, t0, state):
    """Store a checkpoint: the rows since the last one, the packing ``ck`` with the protocol's
    state and the packings it needs again, in one transaction (``store`` None: nothing)."""
    if store is None:
        return
    st = dict(state, aux=sorted(aux), wall=state["wall"] + time.perf_counter() - t0)
    st.pop("rows_stored")
    p = ck.copy()
    p.info = dict(ck.info, **{STATE_KEY: st})
    rows = {k: v[state["rows_stored"]:] for k, v in log.items()}
    store.append_log(run, _storable({k: np.asarray(v) for k, v in rows.items()}),
                     snapshots={"checkpoint": p, **{AUX_PACKINGS[k]: v for k, v in aux.items()}})
    state["rows_stored"] = len(log["phase"])


def _session_packing(ck: Packing) -> Packing:
    """The packing a session opens from: a checkpoint without its state (so that the packings a
    quench yields do not depend on where it was checkpointed)."""
    p = ck.copy()
    p.info = {k: v for k, v in ck.info.items() if k not in (STATE_KEY, MEMORY_KEY)}
    return p


def _open_session(packing, aux, proto, log_path):
    """The LAMMPS session a quench (or search) begins with: from its start, or from the
    checkpoint in ``aux`` (popped), evaluated as after the checkpoint's own reopening (the
    computes are current), or from a search's hand-over (``MEMORY_KEY`` in its info) in the
    memory state the search left: nothing evaluated, as nothing was in the session that made it."""
    ck = aux.pop("checkpoint", None)
    memory = None if ck is None else ck.info.get(MEMORY_KEY)
    s = LammpsSession(packing if ck is None else _session_packing(ck), k_v=proto.k_v, pair=proto.pair, log=log_path,
                      log_append=ck is not None, memory_state=memory)
    if ck is not None and memory is None:
        s._evaluate()
    return s


def quench_params(proto: QuenchProtocol, p0: Optional[float] = None) -> dict:
    """The parameters a quench to ``p0`` with ``proto`` records (`OPTIONAL_FIELDS` only when set);
    without ``p0``, those of its jamming search (`granshear.jamming_search.search_params`)."""
    pr = {k: getattr(proto, k) for k in QuenchProtocol.__dataclass_fields__
          if k != "fire" and not (k in OPTIONAL_FIELDS and getattr(proto, k) is None)}
    return dict(p0=float(p0), **pr, fire=proto.fire.__dict__) if p0 is not None else dict(pr, fire=proto.fire.__dict__)


#: width of the log's text columns in a store (phase, status): appended rows must fit the column
TEXT_WIDTH = 32


def _storable(rows: dict) -> dict:
    """Rows as stored: text as fixed-width bytes of `TEXT_WIDTH` (a checkpointed log grows by parts)."""
    out = {}
    for k, v in rows.items():
        v = np.asarray(v)
        if v.dtype.kind == "U":
            if v.size and max(len(x) for x in v.tolist()) > TEXT_WIDTH:
                raise ValueError(f"log column {k!r}: a value longer than {TEXT_WIDTH} characters")
            v = v.astype(f"S{TEXT_WIDTH}")
        out[k] = v
    return out


def store_quench(store, name: str, start: Packing, res: QuenchResult, overwrite: bool = False):
    """Write a quench run: params/provenance, the step log, the start, jammed and P0 packings."""
    store.create_run(name, "quench", res.params, overwrite=overwrite, provenance_=res.provenance)
    store.append_log(name, _storable(res.log))
    store.finish_run(name, res.summary(), snapshots={"start": start, "jammed": res.packing_jammed,
                                                     "p0": res.packing})
