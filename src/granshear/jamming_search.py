"""One jamming search for several target pressures (paper, Methods: the jammed configuration is
compressed by dphi_p to each P0).

A quench (`granshear.quench`) is a jamming search (steps 1-2: dphi0 halving to dphi_min, jammed
<=> E/N > e_jam) followed by the compression of the jammed state to P0 (steps 3-4). The search
does not depend on P0, so the P0 = 1e-2 and P0 = 10 samples of one start would make the same
search twice (at N = 1000, 36-52 % of a P0 = 10 quench's minimisations). `jamming_search` makes
it once, with the quench's own state machine and checkpoints, and stops where the compression
begins; ``quench(start, p0, search=...)`` goes on from there, bit for bit the quench that makes its
own search: the same phi_j, log rows, minimisations, iterations and P0 packing.

    from granshear.jamming_search import jamming_search
    js = jamming_search(start, dphi0=1e-4, store=st, run="jamming")
    soft, hard = quench(start, 1e-2, dphi0=1e-4, search=js), quench(start, 10.0, dphi0=1e-4, search=js)

NOTE (why the hand-over stores the LAMMPS session's memory state): a LAMMPS instance opened
afresh from the jammed packing is not the session that found it. It holds the atoms in id order
(the session: in the order its spatial sorts left them, which within one sort bin depends on
the history) and its step counter at 0 (the session: the steps of every minimisation so far, so
the sorts every 1000 steps fall elsewhere); both change the order of the force sums, hence the
last bits, and FIRE amplifies them. Measured (N = 64, 3D, P0 = 10): reopened plainly, the quench
ends after 371 minimisations instead of 334 at another P0 packing; with the atoms in the session's
memory order (the data file's rows in that order) but the counter at 0, the same 334
minimisations with other last bits (iterations 304 549 instead of 310 384); with both, the same
quench bit for bit (`granshear.lammps_runtime.LammpsSession.memory_state`). read_data also maps
each position through fractional coordinates (its last bit may change): the positions are set to
the session's own bits after it. With quench checkpoints (``checkpoint_every``) the search
reopens LAMMPS at the same minimisations as the quench it replaces (the interval is part of the
search's identity) and the hand-over is the same.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from .packing import Packing, require_distinct_positions
from .provenance import provenance, to_jsonable
from .quench import (COMPRESSION_FIELDS, LOG_KEYS, MEMORY_KEY, STATE_KEY, QuenchProtocol, _begin, _checkpoint,
                     _open_session, _protocol, _run, _storable, check_search, quench_params, require_stored)

__all__ = ["JammingSearch", "jamming_search", "read_jamming_search", "search_params", "check_search",
           "COMPRESSION_FIELDS", "KIND"]

#: the store kind of a jamming-search run
KIND = "jamming_search"
#: run array holding the hand-over's atom order in memory (N ids: too long for a packing's info)
ORDER_ARRAY = "handover_order"


@dataclass
class JammingSearch:
    """Result of `jamming_search`: steps 1-2 of a quench, stopped where the compression to P0
    begins. ``handover``: the session's state there (positions and box; info: the protocol's
    state under `granshear.quench.STATE_KEY` and the LAMMPS memory state under ``MEMORY_KEY``);
    ``source``: where it is stored (``store``, ``run``; None when not stored)."""

    start: Packing
    packing_jammed: Packing
    handover: Packing
    phi_j: float
    pressure_jammed: float
    n_minimizations: int
    iterations: int
    wall_time: float
    log: dict
    params: dict
    provenance: dict
    source: dict = field(default_factory=lambda: dict(store=None, run=None))

    @property
    def state(self) -> dict:
        """The protocol's state at the hand-over (a copy)."""
        return dict(self.handover.info[STATE_KEY])

    def summary(self) -> dict:
        keys = ("phi_j", "pressure_jammed", "n_minimizations", "iterations", "wall_time")
        return {k: getattr(self, k) for k in keys}


def search_params(proto: QuenchProtocol) -> dict:
    """The parameters that fix a jamming search: a quench's (`granshear.quench.quench_params`)
    without p0 and `COMPRESSION_FIELDS` (``checkpoint_every`` stays: it decides where LAMMPS is
    reopened, hence the bits)."""
    return {k: v for k, v in quench_params(proto).items() if k not in COMPRESSION_FIELDS}


def jamming_search(packing: Packing, protocol: Optional[QuenchProtocol] = None, progress: bool = False,
                   log_path=None, *, store=None, run: str = "jamming", resume: bool = False,
                   overwrite: bool = False, **kw) -> JammingSearch:
    """Steps 1-2 of `granshear.quench.quench` from ``packing`` (the same keywords but p0; the
    fields of `COMPRESSION_FIELDS` are not used), stopped where the compression to P0 begins.

    Store and resume as the quench's: with ``store`` the search is run ``run`` (kind `KIND`):
    params and start at once, ``checkpoint_every`` checkpoints, and at the end the log, the jammed
    packing, the hand-over (packing ``handover``, its atom order as run array `ORDER_ARRAY`) and
    the summary. ``resume=True`` continues an unfinished stored search from its last checkpoint
    (or from its start), and returns a complete one as stored (its parameters and start must be
    these: ValueError naming what differs)."""
    if not isinstance(packing, Packing):
        raise TypeError(f"packing must be a granshear.Packing, got {type(packing).__name__}")
    if "p0" in kw:
        raise TypeError("jamming_search() takes no p0: the search is the same for every target pressure")
    proto = _protocol(protocol, dict(kw))
    require_distinct_positions(packing, "the jamming search's start packing")  # (before a run is created)
    params = search_params(proto)
    if store is not None and resume and not overwrite and store.has_run(run):
        a = require_stored(store, run, params, KIND)  # (the FIRE budget may differ)
        if a.get("complete"):
            js = read_jamming_search(store, run)
            check_search(js, packing, quench_params(proto, 1.0))
            return js
    t0 = time.perf_counter()
    state, aux, log = _begin(store, run, packing, params, resume, overwrite, kind=KIND)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(desc="jamming search", unit=" minimisations", leave=False, initial=state["n_min"])
    held = [_open_session(packing, aux, proto, log_path)]
    try:
        # (p0 = inf: the compression's tolerance is never read, the search stops before it)
        _run(held, math.inf, proto, state, aux, log, bar, log_path,
             lambda ck: _checkpoint(store, run, ck, aux, log, t0, state), until="compress")
        s = held[0]
        handover = s.packing()
        memory = s.memory_state()
    finally:
        held[0].close()
        if bar is not None:
            bar.close()
    wall = state["wall"] + time.perf_counter() - t0
    st = dict(state, aux=sorted(aux), wall=wall)
    rows_stored = st.pop("rows_stored")
    handover.info = dict(handover.info, **{STATE_KEY: st, MEMORY_KEY: memory})
    conv = dict(n_minimizations=state["n_min"], iterations=state["iters"], tol=proto.fire.tol)
    js = JammingSearch(
        start=packing, packing_jammed=aux["jammed"], handover=handover, phi_j=float(state["phi_j"]),
        pressure_jammed=float(state["P_j"]), n_minimizations=int(state["n_min"]), iterations=int(state["iters"]),
        wall_time=wall, log={k: np.asarray(v) for k, v in log.items()}, params=params,
        provenance=provenance(params=params, seed=packing.info.get("seed"), wall_time=wall, convergence=conv),
        source=dict(store=None if store is None else str(store.path), run=None if store is None else run))
    if store is not None:
        rows = {k: v[rows_stored:] for k, v in js.log.items()}
        store.append_log(run, _storable(rows))
        store.set_run_attrs(run, provenance=js.provenance)
        stored = handover.copy()
        stored.info = dict(handover.info, **{MEMORY_KEY: dict(timestep=memory["timestep"])})
        store.finish_run(run, js.summary(), snapshots={"start": packing, "jammed": js.packing_jammed,
                                                       "handover": stored},
                         arrays={ORDER_ARRAY: np.asarray(memory["order"], dtype=np.int64)})
    return js


def read_jamming_search(store, run: str = "jamming") -> JammingSearch:
    """The complete jamming search stored as run ``run`` of ``store`` (ValueError if it is not
    one, or unfinished); ``source``: the store it was made in (a copy's ``copied_from``)."""
    a = store.run_attrs(run)
    if a.get("kind") != KIND:
        raise ValueError(f"{store.path}: run '{run}' is a {a.get('kind')!r} run, not a jamming search ({KIND!r})")
    if not a.get("complete"):
        raise ValueError(f"{store.path}: run '{run}' is an unfinished jamming search: resume it with "
                         f"jamming_search(..., store=, run='{run}', resume=True)")
    r = a["result"]
    handover = store.read_run_packing(run, "handover")
    memory = dict(handover.info[MEMORY_KEY], order=[int(i) for i in store.read_arrays(run)[ORDER_ARRAY]])
    handover.info = dict(handover.info, **{MEMORY_KEY: memory})
    stored = store.read_log(run)
    log = {k: np.asarray([v.decode() if isinstance(v, bytes) else v for v in stored[k].tolist()]) for k in LOG_KEYS}
    return JammingSearch(
        start=store.read_run_packing(run, "start"), packing_jammed=store.read_run_packing(run, "jammed"),
        handover=handover, phi_j=float(r["phi_j"]), pressure_jammed=float(r["pressure_jammed"]),
        n_minimizations=int(r["n_minimizations"]), iterations=int(r["iterations"]), wall_time=float(r["wall_time"]),
        log=log, params=dict(a["params"]), provenance=dict(a.get("provenance") or {}),
        source=dict(store=a.get("copied_from") or str(store.path), run=run))
