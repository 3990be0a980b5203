"""The runner of strain-path protocols: store, checkpoints, resume, progress, observers.

`run_path` drives one run: it opens the session, asks the protocol's step controller
(`granshear.shear.control`) for each target strain, does the step (`granshear.shear.step`),
lets the controller accept or reject it, and passes every accepted `ShearStep` to the
observers — the `Recorder` (rows in memory and in the store, checkpoints, snapshots), a
progress bar, the caller's. It knows nothing of how steps are chosen or how a minimiser works.
"""
from __future__ import annotations

import json
import time
from typing import Callable, Optional, Sequence

import numpy as np

from ..lammps_runtime import LammpsSession
from ..minimizers import (BUDGET_FIELDS, SwitchParams, note_minimum, record_budget_change, relax, same_but_budget,
                          stored_minimizer)
from ..packing import Packing
from ..provenance import provenance, to_jsonable
from ..store import replaces_on_overwrite
from .path import total_strain
from .checkpoints import RowSink, checkpoint_packing, session_packing
from .protocol import ShearProtocol
from .results import make_result, result_from_store
from .step import LOG_COLUMNS, ShearStep, measure, shear_step

__all__ = ["run_path", "stored_run", "Recorder", "check_packing", "open_session"]


def check_packing(packing):
    """A `Packing` whose tilts lie in the reduced cell (|xy|, |xz| <= L_x/2, |yz| <= L_y/2, as every
    strain step keeps them): a far larger tilt is the same lattice, but LAMMPS' minimum images lose
    digits in it (a tilt of 100 L_x left mean forces 10x the tolerance in an equilibrated packing)."""
    if not isinstance(packing, Packing):
        raise TypeError(f"packing must be a granshear.Packing, got {type(packing).__name__}")
    L, t = packing.box, packing.tilt
    for name, v, edge, lname in (("xy", t[0], L[0], "L_x"), ("xz", t[1], L[0], "L_x"), ("yz", t[2], L[1], "L_y")):
        if abs(v) > 0.5 * edge * (1 + 1e-6):
            raise ValueError(f"the packing's tilt {name} = {v:.6g} lies outside the reduced cell (|{name}| <= "
                             f"{lname}/2 = {0.5 * edge:.6g}): reduce it by whole cell vectors, {name} - round({name}/"
                             f"{lname}) {lname} (the same lattice), keeping the accumulated strain in "
                             "packing.info['strain']")


def open_session(packing, protocol: ShearProtocol, log_path=None, relax_initial=False,
                 log_append=False, checkpoint_of: Optional[str] = None) -> LammpsSession:
    """A session on ``packing``, minimised first (``relax_initial``) or checked to be at
    mechanical equilibrium (mean force <= eq_factor x tol, or unjammed under the halt rule).
    ``log_append``: append to ``log_path`` (checkpoint restarts and resumes of one run).
    ``checkpoint_of``: the packing is that run's stored checkpoint (named in the error: a
    checkpoint off equilibrium was changed after it was stored, it is not the caller's input)."""
    pr, params, halt = protocol, protocol.minimizer, protocol.halt_energy_per_particle
    s = LammpsSession(packing, k_v=pr.k_v, pair=pr.pair, log=log_path, log_append=log_append)
    try:
        if relax_initial:
            relax(s, params, halt)
        else:
            obs = s.observables()
            unjammed = halt > 0 and obs["energy_per_particle"] < halt
            if obs["mean_force"] > pr.eq_factor * params.tol and not unjammed and checkpoint_of:
                raise ValueError(
                    f"{checkpoint_of} is not at mechanical equilibrium (mean residual force per particle "
                    f"{obs['mean_force']:.3e} > {pr.eq_factor:g} x tol): it was changed after it was stored; "
                    "check the store (granshear info --check) or discard the run to start it again")
            if obs["mean_force"] > pr.eq_factor * params.tol and not unjammed:
                raise ValueError(
                    f"the packing is not at mechanical equilibrium: mean residual force per particle "
                    f"{obs['mean_force']:.3e} > {pr.eq_factor:g} x tol ({params.tol:.1e}). Quench/minimise it first "
                    "(granshear.quench.quench) or pass relax_initial=True.")
            if isinstance(params, SwitchParams):   # the switch decides its next step by this minimum's E/N
                note_minimum(s, obs["energy_per_particle"])
    except BaseException:
        s.close()
        raise
    return s


_MISSING = {"fine_index": 0, "trials": 0, "trial_iterations": 0, "event": 0}  # the initial row


class Recorder:
    """Observer: keeps the rows and labelled snapshots in memory and passes them on to the
    run's `RowSink` (the store)."""

    def __init__(self, sink: RowSink, snapshot_labels, columns=LOG_COLUMNS):
        self.columns = tuple(columns)
        self.rows = {k: [] for k in self.columns}
        self.snapshots = {}
        self.labels = snapshot_labels  # step index -> label
        self.sink = sink

    def __call__(self, st: ShearStep):
        r = st.row()
        for k in self.columns:
            self.rows[k].append(r.get(k, _MISSING.get(k, np.nan)))
        r = {k: self.rows[k][-1] for k in self.columns}
        label = self.labels.get(st.index)
        if label is not None:
            self.snapshots[label] = st.packing
        self.sink.add(st.index, r, {label: st.packing} if label is not None else None)


def jsonable(x):
    return json.loads(json.dumps(to_jsonable(x), sort_keys=True))


#: stored parameters that belong to the run and are not compared: a resumed run keeps its own
#: (the checkpoint interval decides where its LAMMPS instance restarts, so it must not change;
#: runs stored before it existed lack it and resume with the caller's). NOTE: "controller" is
#: compared: fixed-step runs never store it, adaptive ones always do, so a fixed-step run is
#: never resumed as an adaptive one (or the other way round)
RUN_PROPERTIES = ("checkpoint_every",)


def stored_run(store, run, run_params, packing, resume, overwrite, kind=None):
    """The store of a runner and its run: (Store, attrs of an existing run to continue or None
    when it is to be created, overwrite). Refuses, naming what differs: a run of another kind
    under the same name (``kind``, default ``run_params["kind"]``), a run started with other
    parameters or from another packing, and an existing run without resume/overwrite. Used by
    aqs/cycle/decompress_to_jamming and the frictional pipeline."""
    from ..store import Store

    st = store if isinstance(store, Store) else Store(store)
    if not run:
        raise ValueError("run (the name of the run in the store) is required when store is given")
    kind = kind if kind is not None else run_params.get("kind")
    if not st.has_run(run) or overwrite:
        return st, None, overwrite
    attrs = st.run_attrs(run)
    if kind is not None and attrs.get("kind") != kind:
        raise ValueError(f"{st.path}: run '{run}' is a {attrs.get('kind')!r} run, not {kind!r}: use another run "
                         "name, or overwrite=True (--overwrite) to replace it")
    if "initial" not in st.run_packings(run) and int(attrs.get("last_complete_step", -1)) < 0:
        return st, None, True  # killed between creating the run and storing its start: nothing to keep
    if not resume:
        raise FileExistsError(f"{st.path}: run '{run}' exists; pass resume=True to continue it or "
                              "overwrite=True to replace it")
    budget = compare_stored_run(st, run, attrs, run_params, packing)
    if budget is not None:
        attrs = record_budget_change(st, run, attrs, *budget)
    return st, attrs, overwrite


def start_differences(stored: Packing, packing: Packing) -> list:
    """The fields in which ``packing`` is not, bit for bit, the start ``stored`` (d, n,
    positions, diameters, box, tilt)."""
    diff = [k for k in ("d", "n") if getattr(stored, k) != getattr(packing, k)]
    for k in ("positions", "diameters", "box", "tilt"):
        a, b = np.asarray(getattr(stored, k)), np.asarray(getattr(packing, k))
        if a.shape != b.shape or not np.array_equal(a, b):
            diff.append(k)
    return diff


def compare_stored_run(st, run, attrs, run_params, packing):
    """Compare the stored run ``run`` (``attrs``) with a request, writing nothing: ValueError
    naming what differs -- its parameters but the minimiser's iteration budget (`BUDGET_FIELDS`),
    or its start, compared bit for bit with the stored ``initial`` packing. Returns (started,
    requested) budgets when only the budget differs, else None."""
    old = {k: v for k, v in attrs["params"].items() if k not in RUN_PROPERTIES}
    new_cmp = {k: v for k, v in jsonable(run_params).items() if k not in RUN_PROPERTIES}
    for d in (old, new_cmp):   # minimiser parameters added since the run was stored: the values it used
        if isinstance(d.get("minimizer"), dict):
            d["minimizer"] = stored_minimizer(d["minimizer"])
    mo, mn = old.get("minimizer"), new_cmp.get("minimizer")
    budget_only = isinstance(mo, dict) and isinstance(mn, dict) and same_but_budget(mo, mn)
    if budget_only:  # another iteration budget only: every converged step is the same (BUDGET_FIELDS)
        new_cmp["minimizer"] = mo
    if old != new_cmp:
        diff = sorted(k for k in set(old) | set(new_cmp) if old.get(k) != new_cmp.get(k))
        if "minimizer" in diff and isinstance(mo, dict) and isinstance(mn, dict):
            diff[diff.index("minimizer")] = "minimizer (" + ", ".join(
                f"{k}: stored {mo.get(k)!r}, requested {mn.get(k)!r}"
                for k in sorted(set(mo) | set(mn)) if mo.get(k) != mn.get(k)) + ")"
        raise ValueError(f"{st.path}: run '{run}' was started with other parameters (differ: {diff}); "
                         "use another run name or overwrite=True")
    diff = start_differences(st.read_run_packing(run, "initial"), packing)
    if diff:
        raise ValueError(f"{st.path}: run '{run}' was started from another packing (differ: {diff}; compared bit "
                         "for bit with its stored start, packing 'initial'); use another run name or overwrite=True")
    if budget_only:
        return {k: mo.get(k) for k in BUDGET_FIELDS}, {k: mn.get(k) for k in BUDGET_FIELDS}
    return None


def check_stored_run(store, run, run_params, packing, kind=None):
    """What `stored_run` refuses about run ``run`` of ``store`` for this request, checked
    without writing anything (a caller's checks before its first write): another kind, other
    parameters (the budget aside), another start. Returns the run's attrs, or None when there is
    no such run or nothing in it to keep."""
    if not store.has_run(run):
        return None
    attrs = store.run_attrs(run)
    kind = kind if kind is not None else run_params.get("kind")
    if kind is not None and attrs.get("kind") != kind:
        raise ValueError(f"{store.path}: run '{run}' is a {attrs.get('kind')!r} run, not {kind!r}: use another run "
                         "name, or overwrite=True (--overwrite) to replace it")
    if "initial" not in store.run_packings(run):
        return None
    compare_stored_run(store, run, attrs, run_params, packing)
    return attrs


@replaces_on_overwrite
def run_path(packing: Packing, waypoints: Sequence[float], protocol: ShearProtocol, *, kind: str, store=None,
             run: Optional[str] = None, resume: bool = True, overwrite: bool = False,
             observers: Sequence[Callable[[ShearStep], None]] = (), progress: bool = False, log_path=None,
             extra_params: Optional[dict] = None):
    """Run ``protocol`` along ``waypoints`` (accumulated strains, the first = the packing's) and
    return a `ShearResult`/`CycleResult` (from the store when one is given).

    Every ``protocol.flush_every``-th step is a checkpoint: rows and packing stored together
    and the LAMMPS instance reopened from that packing, with or without a store, so that a
    resumed run is bit for bit the uninterrupted one (`granshear.shear.checkpoints`)."""
    check_packing(packing)
    observers = list(observers or ())
    for i, o in enumerate(observers):
        if not callable(o):
            raise TypeError(f"observers[{i}] must be a callable taking each ShearStep, got {o!r}")
    pr = protocol
    ctrl = pr.controller()
    ctrl.plan(waypoints)
    run_params = pr.identity(kind, waypoints, packing, extra_params)
    labels = ctrl.snapshot_labels(pr.snapshot_strains, pr.snapshot_every)

    st_obj, start, resumed, initial, stored = None, 0, -1, packing, None
    every = pr.flush_every
    if store is not None:
        st_obj, attrs, overwrite = stored_run(store, run, run_params, packing, resume, overwrite, kind=kind)
        if attrs is not None:
            if attrs.get("complete"):
                return result_from_store(st_obj, run, kind, -1)
            last = int(attrs["last_complete_step"])
            every = int(attrs["params"].get("checkpoint_every", every))  # the run keeps its own interval
            if last >= 0 and "checkpoint" in st_obj.run_packings(run):
                initial = st_obj.read_run_packing(run, "checkpoint")
                resumed = int(initial.info.get("checkpoint_step", last))  # runs stored before: at the last row
                start, stored = resumed + 1, st_obj.read_log(run)
            elif last >= 0:
                raise RuntimeError(f"{st_obj.path}: run '{run}' has {last + 1} stored rows but no checkpoint; "
                                   "pass overwrite=True to start it again")
        else:
            st_obj.create_run(run, kind, run_params, overwrite=overwrite,
                              provenance_=provenance(params={**run_params, "protocol": pr.as_dict()}))
            st_obj.append_log(run, {}, snapshots={"initial": packing})

    t0 = time.perf_counter()
    columns = LOG_COLUMNS + tuple(ctrl.columns)
    sink = RowSink(st_obj, run, pr.flush_seconds, stored, compare=[c for c in columns if c != "wall_time"])
    rec = Recorder(sink, labels, columns)
    obs_list = [rec] + list(observers or ())
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=ctrl.expected_steps and ctrl.expected_steps + 1, initial=start, desc=kind, unit="step",
                   leave=False)
        obs_list.append(lambda s_: (bar.update(1), bar.set_postfix(eps=f"{s_.strain:.4f}", sigma=f"{s_.stress:.3g}")))
    eps0 = total_strain(initial)
    if start == 0 and abs(eps0 - float(waypoints[0])) > 1e-12:
        raise ValueError(f"the packing is at strain {eps0}, the path starts at {waypoints[0]}")
    session = open_session(session_packing(initial), pr, log_path, pr.relax_initial and start == 0,
                           log_append=start > 0,
                           checkpoint_of=f"the stored checkpoint (step {start - 1}) of run '{run}' in {st_obj.path}"
                           if start > 0 else None)
    params, halt = pr.minimizer, pr.halt_energy_per_particle
    try:
        if start == 0:
            prev = measure(session, 0, float(waypoints[0]), None, time.perf_counter())
            for o in obs_list:
                o(prev)
        else:
            ctrl.load_state(initial.info.get("controller", {}))
            prev = _resumed_step(start - 1, initial, stored)
        while True:
            if prev.index % every == 0 and prev.index >= start:
                ck = checkpoint_packing(prev.packing, prev.index, ctrl.state())
                sink.checkpoint(ck)
                session.close()
                session = open_session(session_packing(ck), pr, log_path, False, log_append=True)
            target = ctrl.next_target(prev)
            if target is None:
                break
            st = shear_step(session, prev.strain, target, params, prev.index + 1, halt)
            if not ctrl.review(prev, st):
                session.load(prev.packing)
                if isinstance(params, SwitchParams):   # (the switch's next step starts from this minimum)
                    note_minimum(session, prev.energy)
                continue
            for o in obs_list:
                o(st)
            prev = st
        rec.snapshots["final"] = prev.packing
        sink.snapshots["final"] = prev.packing
        sink.flush()
    finally:
        session.close()
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0
    if st_obj is not None:
        return result_from_store(st_obj, run, kind, resumed, finish=True, wall=wall)
    log = {k: np.asarray(v) for k, v in rec.rows.items()}
    return make_result(kind, log, rec.snapshots, run_params, wall, None, None, resumed)


def _resumed_step(index, checkpoint: Packing, log: dict) -> ShearStep:
    """The `ShearStep` of the stored checkpoint a resumed run continues from: its stored row
    (already in the log) with the checkpoint packing; the strain is the checkpoint's own."""
    row = {k: log[k][index] for k in LOG_COLUMNS if k in log and len(log[k]) > index}
    if int(row.get("step", index)) != index:
        raise RuntimeError(f"stored log row {index} is step {row.get('step')}: the run's log is inconsistent")
    f = lambda k, default=float("nan"): float(row[k]) if k in row else default  # noqa: E731
    return ShearStep(index=int(index), strain=total_strain(checkpoint), stress=f("stress"),
                     pressure=f("pressure"), energy=f("energy"), z=f("z"), z_nonrattler=f("z_nonrattler"),
                     n_rattlers=int(f("n_rattlers", -1)), iterations=int(f("iterations", 0)),
                     mean_force=f("mean_force"), max_force=f("max_force"), wall_time=f("wall_time", 0.0),
                     flips=int(f("flips", checkpoint.info.get("tilt_flips", 0))), halted=bool(f("halted", 0)),
                     packing=checkpoint)
