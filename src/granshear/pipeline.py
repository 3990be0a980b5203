"""One sample through the whole simulation pipeline, resumable stage by stage:

    [swap MC at phi_g | random start] -> quench to phi_j and P0 -> AQS shear to max_strain

Everything goes to one per-sample HDF5 store (runs ``swapmc``, ``quench``, ``shear`` and a
``sample`` run recording the task, then holding the summary; ``complete`` marks it done).
Calling `sample_task` again on the same store skips every finished stage and resumes AQS from
its last complete step, so a killed ensemble restarts where it stopped; every reused stage is
compared with the request first and a mismatch refused listing the keys (docs/reliability.md).
Used by `granshear.ensemble` and the workflow scenes.
"""
from __future__ import annotations

import contextlib
import math
import time
from pathlib import Path
from typing import Optional

import numpy as np

__all__ = ["sample_task", "prepare_task", "SAMPLE_DEFAULTS", "PREP_KEYS"]

SAMPLE_DEFAULTS = dict(
    n=128, d=3, phi_g=None, phi_start=0.62, sweeps=2000, swap_fraction=0.2, swap_window=None, p0=1e-2, max_strain=0.3,
    step=1e-3, seed=0, k_v=1e3, tol=1e-11, dphi0=1e-4, dphi_min=1e-6, dphi_p=1e-5, snapshot_strains=(), prep=None,
    max_step=None, min_tau=None, max_sweeps=None, aqs_minimizer=None, aqs_maxiter=None, checkpoint_every=None,
    quench_maxiter=None, quench_checkpoint_every=None, shared_jamming=None, ladder_from=None, ladder_prep=None,
    eq_rule=None, chain_spacing=None, chain_prev=None,
)
# NOTE: max_step (None = the paper's fixed steps; a strain = event-resolved adaptive AQS steps,
# `granshear.shear.control.AdaptiveSteps`) is recorded on the sample only when set, so a task
# without it stores exactly the parameters it stored before and finished samples of older runs
# are still reused.
# min_tau (None = a fixed number of sweeps; a number = swap MC in chunks until the production
# covers that many tau_alpha measured from F_s *and* Z is stationary over the last two chunks,
# `granshear.swapmc.equilibrate_until`, the first chunk ``sweeps`` long, all at most
# ``max_sweeps``, default MAX_SWEEPS_FACTOR * sweeps) is optional in the same way.
# aqs_minimizer (None = the default, the paper's FIRE; a name of granshear.minimizers.MINIMIZERS,
# e.g. "plbfgs") is the AQS shear's minimiser only -- the quench stays FIRE (measured with
# plbfgs at N = 256: 19x fewer iterations, 1.6x the wall time, docs/minimisers.md) -- and is
# optional in the same way.
# aqs_maxiter (None = FireParams' default, 1e6) is the AQS FIRE's iteration budget per step: not
# physics (`granshear.minimizers.BUDGET_FIELDS`: every step that converges within a smaller budget
# is bit for bit the same with a larger one), so it is left out of the comparison with a stored
# sample and may be raised to resume a sample whose step ran out of it; the shear run records
# each change (``budget_changes``)
# quench_maxiter (None = FireParams' default, 1e6) is the same budget for every FIRE minimisation of
# the quench and of its jamming search (`granshear.quench.fire_differences`): left out of the
# comparison with a stored quench or search in the same way, so a search or quench that stopped on
# an unconverged minimisation resumes from its last checkpoint with a larger one (the run records
# each change, ``budget_changes``, from the minimisation on which it applies)
# checkpoint_every (None = the shear's default, 50 steps) is the AQS checkpoint interval: part of
# the shear run's identity (the LAMMPS restarts fall there), so recorded only when set, like the
# others. A checkpoint costs ~0.08 s (docs/reliability.md); a killed sample loses the steps since
# its last one, so runs whose steps take minutes (N = 8000) want a few steps, not 50.
# quench_checkpoint_every (None = no checkpoints: a killed quench starts again from its start) is
# the quench's checkpoint interval in minimisations (`granshear.quench.quench`): part of the
# quench's identity in the same way. At N = 8000 a quench is most of a day; every 50
# minimisations (~20 s each there) bounds what a kill loses to ~15 min.
# shared_jamming (None = each sample makes its quench's jamming search; True = the search is made
# once per start, in the preparation's store (task key prep) or else in the sample's, as run
# SEARCH_RUN, and the quench goes on from it: bit for bit the same quench, `granshear.jamming_search`)
# is part of the sample's identity, recorded only when set, like the others.
# eq_rule (None = a new chain is judged by EQ_RULE; 'settled-eos-v1' = by settled-v2 *and* Z agreeing
# with the bracketed equilibrium Z tabulated in granshear.swapmc.eos, EQ_RULES) is part of the
# preparation's identity, recorded only when set, like the others; a stored chain keeps its rule.
# ladder_from (None = the chain starts from `granshear.swapmc.grow` at phi_g; a packing fraction
# below phi_g = the compression ladder: the chain starts from `granshear.swapmc.compress` of the
# equilibrated final state of the preparation at ladder_from with the same seed, read from the
# store ``ladder_prep`` -- a location, like ``prep``, never compared) is part of the preparation's
# identity (PREP_KEYS), recorded only when set, like the others; the chain records its start's
# digest. Above phi ~ 0.63 it is far cheaper than ageing out of the grown state (docs/swapmc.md).
# chain_spacing (None = an independent preparation; a number x > 0 = the next state of one swap-MC
# chain: the preparation is a run of x tau_alpha sweeps from the final state of the preparation in
# the store ``chain_prev`` -- a location, never compared -- at that chain's delta, tau_alpha being
# the one the chain's first preparation measured while it was judged by its rule; accepted only if
# F_s(k_peak) between its start and its end is < 1/e, `granshear.swapmc.sample_chain`'s test) is
# part of the preparation's identity, recorded only when set, like the others; the link (start
# digest, spacing, tau_alpha, delta, F_s) is the store's run `CHAIN_RUN`. A chain of N samples
# costs one equilibration + (N - 1) x spacings instead of N equilibrations (docs/swapmc.md).
OPTIONAL_NONE = ("max_step", "min_tau", "max_sweeps", "aqs_minimizer", "aqs_maxiter", "checkpoint_every",
                 "quench_maxiter", "quench_checkpoint_every", "shared_jamming", "ladder_from", "ladder_prep", "eq_rule",
                 "chain_spacing", "chain_prev")
#: task keys that bound the effort only, never the result: not compared with a stored sample
BUDGET_KEYS = ("aqs_maxiter", "max_sweeps", "quench_maxiter")
# NOTE: max_sweeps (a min_tau chain's bound) is a budget too: a chain is the same chain whatever
# the bound (stored chunks keep their lengths), so raising it continues a preparation refused for
# running out of it (`swapmc.chain._record_chain`) instead of making another task
#: the stationarity check of a min_tau preparation made by the legacy rule: Z of the last two
#: chunks within this many combined error bars (recorded with the chain)
STATIONARY_SIGMA = 3.0
#: the equilibration rule of a new min_tau preparation (`granshear.swapmc.rule`, defaults); a
#: stored chain is resumed and judged by the rule it was made with (`_chain_rule`)
EQ_RULE = "settled-v2"
#: the values of task key ``eq_rule`` (None: EQ_RULE for a new chain): 'settled-eos-v1' judges a
#: new chain by `granshear.swapmc.rule.EOSRule` with the bracketed equilibrium Z tabulated for its
#: (n, d, phi_g, swap_window) in `granshear.swapmc.eos` (none tabulated: ValueError at the task)
EQ_RULES = ("settled-v2", "settled-eos-v1")
#: default bound on a min_tau preparation's sweeps, in units of ``sweeps``
MAX_SWEEPS_FACTOR = 8


def _recorded(t: dict) -> dict:
    """The task as recorded on the ``sample`` run (optional keys left out while None)."""
    return {k: v for k, v in t.items() if not (k in OPTIONAL_NONE and v is None)}
#: the task keys that fix the swap-MC preparation (samples equal in these share one state)
PREP_KEYS = ("n", "d", "phi_g", "sweeps", "seed", "swap_fraction", "swap_window", "min_tau", "max_sweeps",
             "ladder_from", "eq_rule", "chain_spacing")
#: task keys that say where something is, not what it is: never compared with a stored record
LOCATION_KEYS = ("prep", "ladder_prep", "source", "chain_prev")
#: the run of a chain preparation (``chain_spacing``) that records its link to the one before
CHAIN_RUN = "chain_link"
#: the task keys that fix the shared jamming search of a ``shared_jamming`` preparation beside
#: `PREP_KEYS` (which fix its start; phi_start: a random start's)
SEARCH_KEYS = ("phi_start", "k_v", "tol", "dphi0", "dphi_min", "quench_checkpoint_every", "shared_jamming",
               "quench_maxiter")
#: the run holding a shared jamming search (in a preparation's store, and copied into each sample's)
SEARCH_RUN = "jamming"


def _check_shared_jamming(t: dict):
    """``shared_jamming``: None or False (off; False is stored as None) or True, else ValueError."""
    v = t.get("shared_jamming")
    if v is not None and not isinstance(v, bool):
        raise ValueError(f"shared_jamming must be True (one jamming search per start, shared by its P0 samples) or "
                         f"None/False (each sample makes its own), got {v!r}")
    if v is False:
        t["shared_jamming"] = None


def _search_kw(t: dict) -> dict:
    """The protocol keywords of task ``t``'s jamming search (its quench's, without dphi_p)."""
    ck = {} if t["quench_checkpoint_every"] is None else dict(checkpoint_every=int(t["quench_checkpoint_every"]))
    return dict(k_v=t["k_v"], tol=t["tol"], dphi0=t["dphi0"], dphi_min=t["dphi_min"], **ck, **_quench_budget(t))


def _quench_budget(t: dict) -> dict:
    """The FIRE budget keyword of task ``t``'s quench and jamming search (only when set)."""
    return {} if t.get("quench_maxiter") is None else dict(maxiter=int(t["quench_maxiter"]))


@contextlib.contextmanager
def _quench_budget_note(st, t: dict):
    """Name the way on when a quench's (or its jamming search's) minimisation runs out of its FIRE
    budget: the note on the `NotConvergedError` says which task key raises it."""
    from .lammps_runtime import FireParams, NotConvergedError

    try:
        yield
    except NotConvergedError as exc:
        if "budget maxiter" in str(exc):
            now = t.get("quench_maxiter") or FireParams.maxiter
            every = t.get("quench_checkpoint_every")
            kept = (f"up to its last checkpoint are stored (every {every} minimisations)" if every else
                    "are not kept (quench_checkpoint_every is unset: it starts again)")
            exc.add_note(f"{st.path}: the quench's minimisations {kept}. "
                         f"Resume it with a larger FIRE budget, task key quench_maxiter (now {now}; a scene: "
                         f"--set quench_maxiter={10 * now}): a budget is not physics, every minimisation that "
                         "converged stays bit for bit the same (the run records the change, budget_changes)")
        raise


def _search_is_for(st, t: dict, start) -> bool:
    """True if store ``st`` holds a complete jamming search (run `SEARCH_RUN`) of task ``t`` from ``start``."""
    import json

    from .jamming_search import KIND, search_params
    from .provenance import to_jsonable
    from .quench import _protocol, fire_differences

    if not (st.has_run(SEARCH_RUN) and st.run_attrs(SEARCH_RUN).get("complete")):
        return False
    a = st.run_attrs(SEARCH_RUN)
    want = json.loads(json.dumps(to_jsonable(search_params(_protocol(None, _search_kw(t))))))
    s0 = st.read_run_packing(SEARCH_RUN, "start")
    return (a.get("kind") == KIND and not fire_differences(a["params"], want) and s0.n == start.n and s0.d == start.d
            and np.array_equal(s0.positions, start.positions) and np.array_equal(s0.diameters, start.diameters)
            and np.array_equal(s0.box, start.box))


def _search_into(st, t: dict, start):
    """Task ``t``'s jamming search from ``start`` in store ``st`` (run `SEARCH_RUN`): the stored one
    (checked: ValueError naming what differs), an unfinished one resumed, or made."""
    from .jamming_search import jamming_search

    return jamming_search(start, store=st, run=SEARCH_RUN, resume=True, **_search_kw(t))


def _shared_search(st, t: dict, start):
    """The search a ``shared_jamming`` sample goes on from: its store's, else its preparation's
    (task key ``prep``) copied in when it is this task's (the same start and protocol), else made
    in the sample's store (a standalone sample; fig3 makes it in prep/ before the samples)."""
    from .store import Store

    if not st.has_run(SEARCH_RUN):
        prep = Store(t["prep"], create=False) if t["prep"] and Path(t["prep"]).is_file() else None
        if prep is not None and _search_is_for(prep, t, start):
            st.copy_run_from(prep, SEARCH_RUN)
    return _search_into(st, t, start)


def _search_summary(js) -> dict:
    return {} if js is None else dict(phi_j=js.phi_j, jamming_minimizations=js.n_minimizations,
                                      jamming_iterations=js.iterations, jamming_wall_time=js.wall_time)


def _max_sweeps(t: dict) -> int:
    return int(t["max_sweeps"]) if t["max_sweeps"] is not None else MAX_SWEEPS_FACTOR * int(t["sweeps"])


def _check_eq_rule(t: dict):
    """``eq_rule``: None or one of `EQ_RULES`, with min_tau (a chain judged by its rule) and, for
    'settled-eos-v1', a bracketed Z tabulated at the task's state point; ValueError otherwise."""
    v = t.get("eq_rule")
    if v is None:
        return
    if v not in EQ_RULES:
        raise ValueError(f"eq_rule must be None (the default, {EQ_RULE!r}) or one of {list(EQ_RULES)}, got {v!r}")
    if t.get("min_tau") is None or t["phi_g"] is None:
        raise ValueError("eq_rule needs min_tau and phi_g: it is the rule that judges a swap-MC chain")
    _new_chain_rule(t)  # (settled-eos-v1 without a tabulated bracket: ValueError here, before any work)


def _new_chain_rule(t: Optional[dict]):
    """The rule a new chain of task ``t`` is made with: its ``eq_rule`` (settled-eos-v1: with the
    bracketed Z tabulated for its state point) or `EQ_RULE`."""
    from .swapmc.rule import resolve_rule

    if t is not None and t.get("eq_rule") == "settled-eos-v1":
        from .swapmc.eos import eos_rule

        return eos_rule(int(t["n"]), int(t["d"]), float(t["phi_g"]), t["swap_window"])
    return resolve_rule((t or {}).get("eq_rule") or EQ_RULE)


def _chain_rule(st, t: Optional[dict] = None):
    """The rule of the min_tau chain in store ``st``: its own if one is stored (None = legacy,
    chains made before the rule was recorded), else `_new_chain_rule`'s, as params."""
    if st is not None and st.has_run("swapmc") and st.run_attrs("swapmc").get("kind") == "swapmc_chain":
        return st.run_attrs("swapmc")["params"].get("rule")
    return _new_chain_rule(t).params()


def _rule_kw(rule) -> dict:
    return dict(stationary_sigma=STATIONARY_SIGMA) if rule is None else dict(rule=rule)


def _swapmc_params(t: dict, st=None) -> dict:
    """The swap-MC run parameters a task implies (as `equilibrate`, or with ``min_tau``
    `equilibrate_until`, stores them; a chain's rule: the one stored in ``st``, `_chain_rule`)."""
    if t.get("chain_spacing") is not None:  # (the link, `CHAIN_RUN`, holds the rest: `_link_params`)
        return dict(n=int(t["n"]), d=int(t["d"]), phi=float(t["phi_g"]), seed=int(t["seed"]),
                    swap_fraction=float(t["swap_fraction"]), swap_window=t["swap_window"], tune_sweeps=0)
    if t.get("min_tau") is not None:
        return dict(n=int(t["n"]), d=int(t["d"]), phi=float(t["phi_g"]), seed=int(t["seed"]),
                    min_tau=float(t["min_tau"]), swap_fraction=float(t["swap_fraction"]), swap_window=t["swap_window"],
                    first_sweeps=int(t["sweeps"]), max_sweeps=_max_sweeps(t), **_rule_kw(_chain_rule(st, t)))
    return dict(n=int(t["n"]), d=int(t["d"]), phi=float(t["phi_g"]), sweeps=int(t["sweeps"]), seed=int(t["seed"]),
                swap_fraction=float(t["swap_fraction"]), swap_window=t["swap_window"])


def _swapmc_kind(t: dict) -> str:
    if t.get("chain_spacing") is not None:  # (one fixed-length run from the chain's previous state)
        return "swapmc"
    return "swapmc_chain" if t.get("min_tau") is not None else "swapmc"


def _swapmc_runs(st) -> list:
    """The store runs that make up the preparation: ``swapmc`` and, for a min_tau chain, its
    chunks; for a chain preparation (``chain_spacing``), its link `CHAIN_RUN`."""
    a = st.run_attrs("swapmc")
    if a.get("kind") != "swapmc_chain":
        return ["swapmc"] + ([CHAIN_RUN] if st.has_run(CHAIN_RUN) else [])
    return ["swapmc"] + list((a.get("result") or {}).get("chunks") or [])


def _swapmc_start(st, t: dict):
    """The prepared packing (a chain: its last chunk's final state). A min_tau chain that did not
    reach min_tau or stationarity, or a chain preparation whose F_s from its start did not fall
    below 1/e, is refused with its message, never used silently."""
    a = st.run_attrs("swapmc")
    if a.get("kind") != "swapmc_chain":
        if st.has_run(CHAIN_RUN):
            link = st.run_attrs(CHAIN_RUN)
            if not (link.get("complete") and (link.get("result") or {}).get("independent")):
                raise RuntimeError(f"{st.path}: chain preparation not decorrelated from the one before: "
                                   f"{(link.get('result') or {}).get('message', 'its link run is unfinished')}")
        return st.read_packing("swapmc")
    r = a["result"]
    if r.get("status") != 0:
        raise RuntimeError(f"{st.path}: swap-MC preparation not equilibrated: {r.get('message')}")
    return st.read_packing(r["chunks"][-1])


def _swapmc_summary(st) -> dict:
    attrs = st.run_attrs("swapmc")
    a = attrs["result"]
    out = dict(compressibility=a.get("compressibility"), n_tau=a.get("n_tau"), lasted_many_tau=a.get("lasted_many_tau"))
    if attrs.get("kind") == "swapmc_chain":
        out.update(lasted_many_tau=a.get("status") == 0, tau_alpha=a.get("tau_alpha"), swap_sweeps=a.get("sweeps"),
                   z_sigma=a.get("z_sigma"), z_drift_sigma=a.get("z_drift_sigma"), swapmc_message=a.get("message"),
                   swapmc_rule=(attrs["params"].get("rule") or {}).get("name", "legacy"))
        if a.get("verdict") is not None:
            out["swapmc_verdict"] = a["verdict"]
    elif st.has_run(CHAIN_RUN) and st.run_attrs(CHAIN_RUN).get("complete"):
        lk = st.run_attrs(CHAIN_RUN)
        out.update(lasted_many_tau=bool(lk["result"]["independent"]), tau_alpha=lk["params"]["tau_alpha"],
                   swap_sweeps=lk["params"]["spacing_sweeps"], chain_fs=lk["result"]["fs_between"],
                   chain_spacing=lk["params"]["spacing_tau"], swapmc_message=lk["result"]["message"],
                   swapmc_rule=lk["params"].get("rule"))
    return out


def _equilibrate_into(st, t: dict):
    from .swapmc import equilibrate, equilibrate_until

    if t.get("chain_spacing") is not None:
        return _link_into(st, t)
    every = max(10, (int(t["sweeps"]) // 10) // 10 * 10)
    if t.get("min_tau") is None:
        return equilibrate(t["n"], t["d"], float(t["phi_g"]), int(t["sweeps"]), seed=int(t["seed"]),
                           swap_fraction=t["swap_fraction"], swap_window=t["swap_window"], store=st, run_name="swapmc",
                           checkpoint_every=every, resume=True).packing
    equilibrate_until(t["n"], t["d"], float(t["phi_g"]), float(t["min_tau"]), int(t["seed"]),
                      swap_fraction=t["swap_fraction"], swap_window=t["swap_window"], first_sweeps=int(t["sweeps"]),
                      max_sweeps=_max_sweeps(t), store=st, run_name="swapmc", checkpoint_every=every,
                      **_rule_kw(_chain_rule(st, t)), **({"start": _ladder_start(t)} if t.get("ladder_from") else {}))
    return _swapmc_start(st, t)


def _check_chain(t: dict):
    """``chain_spacing``: None, or a number > 0 with phi_g, min_tau (the chain's first preparation
    is judged by its rule; the spacing is in its tau_alpha) and no ladder_from (a chain preparation
    starts from the one before, ``chain_prev``, not from a rung); ValueError naming the key."""
    v = t.get("chain_spacing")
    if v is None:
        return
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not (math.isfinite(v) and v > 0):
        raise ValueError(f"chain_spacing (tau_alpha between consecutive states of one chain) must be a number > 0 "
                         f"or None (an independent preparation), got {v!r}")
    if t["phi_g"] is None or t.get("min_tau") is None:
        raise ValueError("chain_spacing needs phi_g and min_tau: the chain's first preparation is a swap-MC chain "
                         "judged by its rule, whose tau_alpha sets the spacing")
    if t.get("ladder_from") is not None:
        raise ValueError("chain_spacing and ladder_from exclude each other: a chain preparation starts from the one "
                         "before it (chain_prev), only the chain's first one from a rung below")


def _chain_before(t: dict):
    """(packing, tau_alpha, delta, rule name, first seed) of the preparation ``chain_prev``
    that chain preparation ``t`` continues: a finished preparation of the same N, d, phi_g that
    passed its rule (the chain's first: a min_tau chain) or its own link; ValueError otherwise."""
    from .store import Store

    path = t.get("chain_prev")
    if not path:
        raise ValueError(f"chain_spacing = {t['chain_spacing']} needs chain_prev, the store of the chain's preparation "
                         f"before this one (phi_g = {t['phi_g']}, the seed before {t['seed']}), got {path!r}")
    if not Path(path).is_file():
        raise ValueError(f"chain_prev {path}: no such store (make the chain's preparation before this one first)")
    ps = Store(path, create=False)
    if not (ps.has_run("swapmc") and ps.run_attrs("swapmc").get("complete")):
        raise ValueError(f"chain_prev {path}: no finished swap-MC preparation (make the chain's preparation before "
                         "this one first)")
    a = ps.run_attrs("swapmc")
    pp = a["params"]
    want = dict(n=int(t["n"]), d=int(t["d"]), phi=float(t["phi_g"]))
    diff = {k: pp.get(k) for k, v in want.items() if not (pp.get(k) is not None and abs(pp[k] - v) < 1e-12)}
    if diff:
        raise ValueError(f"chain_prev {path} is not a preparation of this chain: stored {diff}, wanted "
                         f"{ {k: want[k] for k in diff} }")
    packing = _swapmc_start(ps, None)  # (refused with its message if it did not pass its rule / link)
    if a.get("kind") == "swapmc_chain":
        r = a["result"]
        return packing, float(r["tau_alpha"]), float(r["delta"]), (pp.get("rule") or {}).get("name", "legacy"), \
            int(pp["seed"])
    if not ps.has_run(CHAIN_RUN):
        raise ValueError(f"chain_prev {path}: a preparation of fixed sweeps, not a chain judged by a rule (min_tau) "
                         "nor a chain preparation: its tau_alpha cannot set the spacing")
    lk = ps.run_attrs(CHAIN_RUN)["params"]
    return packing, float(lk["tau_alpha"]), float(lk["delta"]), lk.get("rule"), int(lk["first_seed"])


def _link_params(t: dict, before=None) -> dict:
    """The identity of chain preparation ``t``'s link (run `CHAIN_RUN`): its start (the digest of
    the preparation before), the chain's first seed, tau_alpha, delta and rule, the spacing
    (``before``: `_chain_before`'s answer, if the caller has it)."""
    from .swapmc.chain import packing_digest

    packing, tau, delta, rule, first = before or _chain_before(t)
    spacing = int(10 * math.ceil(float(t["chain_spacing"]) * tau / 10))
    return dict(n=int(t["n"]), d=int(t["d"]), phi=float(t["phi_g"]), seed=int(t["seed"]),
                spacing_tau=float(t["chain_spacing"]), spacing_sweeps=spacing, tau_alpha=tau, delta=delta, rule=rule,
                first_seed=first, start=packing_digest(packing))


def _link_into(st, t: dict):
    """Chain preparation ``t`` into store ``st``: `CHAIN_RUN` recorded, then one swap-MC run
    ('swapmc') of the link's spacing from the preparation before, at its delta (no tuning), its
    one-origin F_s(k_peak) at the whole spacing measured as `granshear.swapmc.sample_chain`'s
    spacing runs do; the link finished with it (independent: F_s < 1/e). Resumable."""
    from .swapmc import equilibrate
    from .swapmc.chain import INDEPENDENT_FS

    before = _chain_before(t)
    packing = before[0]
    lk = _link_params(t, before)
    if st.has_run(CHAIN_RUN):
        st.require_params(CHAIN_RUN, lk, kind="swapmc_link")
    else:
        st.create_run(CHAIN_RUN, "swapmc_link", lk)
    sp = lk["spacing_sweeps"]
    r = equilibrate(t["n"], t["d"], float(t["phi_g"]), sp, seed=int(t["seed"]), packing=packing, tune_sweeps=0,
                    delta=lk["delta"], max_lag=sp, swap_fraction=t["swap_fraction"], swap_window=t["swap_window"],
                    store=st, run_name="swapmc", checkpoint_every=max(10, sp // 10 // 10 * 10), resume=True)
    if not (len(r.t) and r.t[-1] == sp):  # NOTE: the one-origin lag = the whole run
        raise RuntimeError(f"{st.path}: chain preparation: F_s has no lag {sp} (got {r.t[-1:]})")
    fs = float(r.fs[-1])
    ok = fs < INDEPENDENT_FS
    msg = (f"F_s(k_peak) = {fs:.3f} {'<' if ok else '>='} 1/e after {sp} sweeps = {lk['spacing_tau']:g} tau_alpha of "
           f"the chain (tau_alpha {lk['tau_alpha']:.3g}, first seed {lk['first_seed']})"
           + ("" if ok else ": NOT decorrelated from the preparation before; raise chain_spacing"))
    if not st.run_attrs(CHAIN_RUN).get("complete"):
        st.finish_run(CHAIN_RUN, dict(fs_between=fs, k_peak=float(r.k_peak), independent=ok, message=msg,
                                      compressibility=r.compressibility))
    return _swapmc_start(st, t)


def _check_ladder(t: dict):
    """``ladder_from``: None, or a packing fraction in (0, phi_g) with min_tau set (a chain judged
    by its rule); ValueError naming the key otherwise."""
    v = t.get("ladder_from")
    if v is None:
        return
    if t["phi_g"] is None:
        raise ValueError("ladder_from needs phi_g (a swap-MC preparation); a random start has none")
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not (0 < v < t["phi_g"]):
        raise ValueError(f"ladder_from (the packing fraction of the rung below) must be a number in (0, phi_g = "
                         f"{t['phi_g']}), got {v!r}")
    if t.get("min_tau") is None:
        raise ValueError("ladder_from needs min_tau: a chain started from a compressed state must be run until its "
                         "equilibration rule passes it")


def _ladder_start(t: dict):
    """The start of a ladder chain: `granshear.swapmc.compress` to phi_g of the equilibrated final
    state of the preparation in store ``ladder_prep`` (its phi_g must be ``ladder_from``, its N, d
    and seed this task's; a chain that did not pass its rule is refused with its message)."""
    from .store import Store
    from .swapmc import compress

    _check_ladder(t)
    path = t.get("ladder_prep")
    if not path or not Path(path).is_file():
        raise ValueError(f"ladder_from = {t['ladder_from']} needs ladder_prep, the store of the preparation at "
                         f"phi_g = {t['ladder_from']} (seed {t['seed']}), got {path!r}")
    ps = Store(path, create=False)
    if not (ps.has_run("swapmc") and ps.run_attrs("swapmc").get("complete")):
        raise ValueError(f"ladder_prep {path}: no finished swap-MC preparation (make the rung at phi_g = "
                         f"{t['ladder_from']} first)")
    pp = ps.run_attrs("swapmc")["params"]
    want = dict(n=int(t["n"]), d=int(t["d"]), phi=float(t["ladder_from"]), seed=int(t["seed"]))
    diff = {k: pp.get(k) for k, v in want.items() if not (pp.get(k) == v or (k == "phi" and pp.get(k) is not None
                                                                              and abs(pp[k] - v) < 1e-12))}
    if diff:
        raise ValueError(f"ladder_prep {path} is not the rung below this preparation: stored {diff}, wanted "
                         f"{ {k: want[k] for k in diff} }")
    return compress(_swapmc_start(ps, None), float(t["phi_g"]), seed=int(t["seed"]))


def _start_matches(st, t: dict) -> bool:
    """True if the chain stored in ``st`` started as task ``t`` asks: grown (no ``start`` recorded)
    or compressed from the rung at ``ladder_from``."""
    a = st.run_attrs("swapmc")
    start = (a.get("params") or {}).get("start")
    want = t.get("ladder_from")
    if want is None or start is None:
        return want is None and start is None
    return start.get("phi_from") is not None and abs(float(start["phi_from"]) - float(want)) < 1e-9


def _complete_swapmc(st, t: dict) -> bool:
    """True if store ``st`` holds a complete swap-MC run made with the parameters of task ``t``."""
    if not (st.has_run("swapmc") and st.run_attrs("swapmc").get("complete")):
        return False
    a = st.run_attrs("swapmc")
    old = a["params"]
    want = _swapmc_params(t, st)
    if a.get("kind") == "swapmc_chain" and (a.get("result") or {}).get("status") != 0 and \
            want.get("max_sweeps", 0) > old.get("max_sweeps", 0):
        return False  # (refused for running out of max_sweeps, now raised: to be continued)
    if t.get("chain_spacing") is not None:  # (and its link: the same start, spacing and chain)
        lk = st.run_attrs(CHAIN_RUN) if st.has_run(CHAIN_RUN) else {}
        if not (lk.get("complete") and lk.get("params") == _link_params(t)):
            return False
    elif st.has_run(CHAIN_RUN):
        return False  # (a chain preparation is not the independent one the task asks for)
    return (a.get("kind") == _swapmc_kind(t) and _start_matches(st, t)
            and all(old.get(k) == v for k, v in want.items() if k != "max_sweeps"))


def _check_counts(t: dict):
    """The optional count keys of task ``t`` (budgets and checkpoint intervals): None or an
    integer >= 1; ValueError naming the key otherwise."""
    for key, what in (("aqs_maxiter", "aqs_maxiter must be None (FireParams' default)"),
                      ("quench_maxiter", "quench_maxiter must be None (FireParams' default)"),
                      ("checkpoint_every", "checkpoint_every (AQS steps between checkpoints) must be None (the "
                                           "default, 50)"),
                      ("quench_checkpoint_every", "quench_checkpoint_every (quench minimisations between "
                                                  "checkpoints) must be None (none)")):
        v = t[key]
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1):
            raise ValueError(f"{what} or an integer >= 1, got {v!r}")


def prepare_task(task: dict, path) -> dict:
    """The swap-MC preparation alone (resumable) into the store at ``path``: run ``swapmc`` and a
    ``sample`` run with its summary. Samples equal in `PREP_KEYS` but for P0 (fig3: P0 = 1e-2 and
    10) then start from this one state (task key ``prep``) instead of repeating the same chain."""
    from .store import Store

    t = dict(SAMPLE_DEFAULTS)
    t.update({k: v for k, v in task.items() if k != "key"})
    _check_counts(t)
    _check_shared_jamming(t)
    _check_ladder(t)
    _check_eq_rule(t)
    _check_chain(t)
    if t["phi_g"] is None and not t["shared_jamming"]:
        raise ValueError("prepare_task needs phi_g (a swap-MC preparation) or shared_jamming=True (the jamming "
                         "search of a random start)")
    st = Store(path)
    rec = _recorded({k: t[k] for k in PREP_KEYS})
    if t["phi_g"] is None:
        rec["phi_start"] = t["phi_start"]
    if st.has_run("sample"):  # a finished (or started) preparation: only with these parameters
        st.require_params("sample", rec, kind="prepare", ignore=BUDGET_KEYS)
    _check_swapmc(st, t)
    t0, c0 = time.perf_counter(), time.process_time()
    if t["phi_g"] is not None and not _complete_swapmc(st, t):
        _equilibrate_into(st, t)
    if t["phi_g"] is None:
        from .packing import random_packing

        start = random_packing(t["n"], t["d"], t["phi_start"], seed=t["seed"])
    else:
        start = _swapmc_start(st, t)  # (a chain that is not equilibrated: refused here, with its message)
    # (shared_jamming: the quench's jamming search too, once for the samples of every P0)
    with _quench_budget_note(st, t):
        search = _search_into(st, t, start) if t["shared_jamming"] else None
    summary = dict(key=task.get("key"), seed=t["seed"], phi_g=t["phi_g"], n=t["n"], d=t["d"],
                   **(_swapmc_summary(st) if t["phi_g"] is not None else {}), **_search_summary(search),
                   wall_time=time.perf_counter() - t0, cpu_time=time.process_time() - c0)
    st.create_run("sample", "prepare", rec, overwrite=st.has_run("sample"))
    st.finish_run("sample", summary)
    return summary


def _check_swapmc(st, t: dict):
    """Refuse a stored swap-MC stage made with other parameters than task ``t`` (keys listed)."""
    if t["phi_g"] is not None and st.has_run("swapmc"):
        st.require_params("swapmc", _swapmc_params(t, st), kind=_swapmc_kind(t), only_stored=True,
                          ignore=("max_sweeps",))  # (a budget: `_record_chain`)
        linked = st.has_run(CHAIN_RUN)
        if (t.get("chain_spacing") is not None) != linked:
            stored, asked = (("a chain preparation (run chain_link)", "an independent one") if linked else
                             ("an independent preparation", "a chain preparation (chain_spacing)"))
            raise ValueError(f"{st.path}: run 'swapmc' is {stored}, the task asks for {asked}; use another store or "
                             "overwrite it")
        if t.get("chain_spacing") is not None:
            st.require_params(CHAIN_RUN, _link_params(t), kind="swapmc_link")
            return
        stored = (st.run_attrs("swapmc")["params"].get("rule") or {}).get("name", "legacy")
        if t.get("eq_rule") is not None and stored != t["eq_rule"]:
            raise ValueError(f"{st.path}: run 'swapmc' is a chain judged by rule {stored!r}, the task asks for eq_rule = "
                             f"{t['eq_rule']!r}: a stored chain is judged only by its own rule; give the preparation "
                             "another store (prep) or leave eq_rule out")
        if not _start_matches(st, t):
            start = (st.run_attrs("swapmc")["params"].get("start") or {}).get("phi_from")
            raise ValueError(f"{st.path}: run 'swapmc' started from " + ("the grown state" if start is None else
                             f"the rung at phi_g = {start}") + ", the task asks for " +
                             ("the grown state" if t.get("ladder_from") is None else
                              f"the rung at ladder_from = {t['ladder_from']}") + "; use another store or overwrite it")


def _check_stages(st, t: dict):
    """Compare every stored stage of a sample with task ``t`` before anything is written."""
    from .packing import random_packing

    _check_swapmc(st, t)
    if t["shared_jamming"] and st.has_run(SEARCH_RUN):
        from .jamming_search import KIND, search_params
        from .quench import _protocol

        st.require_params(SEARCH_RUN, search_params(_protocol(None, _search_kw(t))), kind=KIND)
    if st.has_run("quench"):
        start = None
        if t["phi_g"] is None:
            start = random_packing(t["n"], t["d"], t["phi_start"], seed=t["seed"])
        elif _complete_swapmc(st, t):
            start = _swapmc_start(st, t)
        _check_quench(st, t, start)
    if st.has_run("shear"):
        a = st.require_params("shear", dict(step=t["step"], k_v=t["k_v"]), kind="aqs", only_stored=True)
        old = dict(max_strain=(a["params"].get("waypoints") or [None])[-1],
                   tol=(a["params"].get("minimizer") or {}).get("tol"))
        diff = sorted(k for k, v in old.items() if v is not None and v != t[k])
        if diff:
            raise ValueError(f"{st.path}: run 'shear' was made with other parameters (differ: {diff}; stored "
                             f"{ {k: old[k] for k in diff} }); use another store or remove/overwrite it")
        _check_shear(st, t)


def _check_quench(st, t: dict, start):
    """Refuse a stored quench stage made with other parameters, or from another start, than ``t``."""
    a = st.require_params("quench", dict(p0=t["p0"], k_v=t["k_v"], dphi0=t["dphi0"], dphi_min=t["dphi_min"],
                                         dphi_p=t["dphi_p"]), kind="quench", only_stored=True)
    tol = (a["params"].get("fire") or {}).get("tol", t["tol"])
    if tol != t["tol"]:
        raise ValueError(f"{st.path}: run 'quench' was made with other parameters (differ: ['tol']; stored {tol}, "
                         f"requested {t['tol']}); use another store or remove/overwrite it")
    if start is not None and "start" in st.run_packings("quench"):
        s0 = st.read_run_packing("quench", "start")
        if s0.n != start.n or s0.d != start.d or not np.array_equal(s0.positions, start.positions):
            raise ValueError(f"{st.path}: run 'quench' was started from another packing than this task's "
                             "(differ: ['start']); use another store or remove/overwrite it")


def _aqs_kw(t: dict) -> dict:
    """The keywords of task ``t``'s AQS shear (`granshear.shear.aqs`) besides the packing, the
    strains and the store (optional ones only when set: the stored shears of older tasks keep
    their identity)."""
    kw = dict(k_v=t["k_v"], tol=t["tol"], snapshot_strains=tuple(t["snapshot_strains"]))
    if t["max_step"] is not None:
        kw["max_step"] = float(t["max_step"])
    if t["aqs_minimizer"] is not None:
        kw["minimizer"] = t["aqs_minimizer"]
    if t["aqs_maxiter"] is not None:
        kw["maxiter"] = int(t["aqs_maxiter"])
    if t["checkpoint_every"] is not None:
        kw["flush_every"] = int(t["checkpoint_every"])
    return kw


def _shear_request(t: dict, p0_pack):
    """(protocol, stored parameters) of the AQS shear task ``t`` asks for from ``p0_pack``, as
    `granshear.shear.aqs` makes them."""
    from .shear.path import total_strain
    from .shear.protocol import ShearProtocol

    kw = _aqs_kw(t)
    fire = {k: kw.pop(k) for k in ("tol", "maxiter") if k in kw}
    pr = ShearProtocol.build(None, minimizer=kw.pop("minimizer", None), fire=fire, step=t["step"], **kw)
    return pr, pr.identity("aqs", [total_strain(p0_pack), float(t["max_strain"])], p0_pack)


def _check_shear(st, t: dict):
    """Compare a stored shear stage with task ``t`` as its resume will, before anything is
    written: every parameter (the iteration budget aside: `BUDGET_KEYS`) and its start, the
    quench's P0 state (`granshear.shear.runner.check_stored_run`); also its checkpoint interval
    and the snapshots it keeps, which a resume takes from the stored run (so a task asking for
    others would record what the store does not hold)."""
    from .shear.runner import check_stored_run

    if not (st.has_run("quench") and st.run_attrs("quench").get("complete") and "p0" in st.run_packings("quench")):
        return
    p0_pack = st.read_run_packing("quench", "p0")
    pr, params = _shear_request(t, p0_pack)
    a = check_stored_run(st, "shear", params, p0_pack, kind="aqs")
    if a is None:
        return
    stored = dict(checkpoint_every=a["params"].get("checkpoint_every"),
                  snapshot_strains=((a.get("provenance") or {}).get("params") or {}).get("protocol", {}).get(
                      "snapshot_strains"))
    asked = dict(checkpoint_every=int(pr.flush_every), snapshot_strains=[float(x) for x in pr.snapshot_strains])
    diff = sorted(k for k in stored if stored[k] is not None and list(np.atleast_1d(stored[k])) !=
                  list(np.atleast_1d(asked[k])))
    if diff:
        raise ValueError(f"{st.path}: run 'shear' was made with other parameters (differ: {diff}; stored "
                         f"{ {k: stored[k] for k in diff} }, requested { {k: asked[k] for k in diff} }); a stored "
                         "shear keeps its own checkpoints and snapshots: use another store or discard the shear "
                         f"(granshear discard {st.path} shear) to make it again")


def sample_task(task: dict, path) -> dict:
    """Run (or resume) one sample described by ``task`` (keys of `SAMPLE_DEFAULTS`, plus
    ``key``) into the store at ``path``; returns the summary dict."""
    from .packing import random_packing
    from .quench import quench
    from .shear import aqs
    from .store import Store

    t = dict(SAMPLE_DEFAULTS)
    unknown = set(task) - set(t) - {"key"}
    if unknown:
        raise ValueError(f"unknown sample parameter(s) {sorted(unknown)}; known: {sorted(t)}")
    t.update({k: v for k, v in task.items() if k != "key"})
    _check_counts(t)
    _check_shared_jamming(t)
    _check_ladder(t)
    _check_eq_rule(t)
    _check_chain(t)
    if t["aqs_minimizer"] is not None:
        from .minimizers import MINIMIZERS
        if t["aqs_minimizer"] not in MINIMIZERS:
            raise ValueError(f"aqs_minimizer must be None (the paper's FIRE) or one of {sorted(MINIMIZERS)}, "
                             f"got {t['aqs_minimizer']!r}")
    st = Store(path)
    # NOTE: every reused stage is compared with the request (keys listed on a mismatch): the
    # sample's own record first, then each stage (stores killed before the record was written)
    if st.has_run("sample"):
        a = st.require_params("sample", _recorded(t), kind="sample", ignore=LOCATION_KEYS + BUDGET_KEYS)
        if a.get("complete"):
            return dict(a["result"])
    _check_stages(st, t)
    if not st.has_run("sample"):  # (written once the stored stages are known to match)
        st.create_run("sample", "sample", _recorded(t))
    else:  # (a resumed sample holds its store's lock from here, its quench included)
        st.resume_run("sample")
    t0, c0 = time.perf_counter(), time.process_time()
    summary = dict(key=task.get("key"), seed=t["seed"], phi_g=t["phi_g"], p0=t["p0"], n=t["n"], d=t["d"])

    # -- preparation
    if t["phi_g"] is None:
        start = random_packing(t["n"], t["d"], t["phi_start"], seed=t["seed"])
        summary["preparation"] = f"random at phi = {t['phi_start']}"
    else:
        if _complete_swapmc(st, t):
            start = _swapmc_start(st, t)
        else:
            prep = Store(t["prep"], create=False) if t["prep"] and Path(t["prep"]).is_file() else None
            if prep is not None and _complete_swapmc(prep, t):
                for name in _swapmc_runs(prep):  # the shared preparation (same chain)
                    st.copy_run_from(prep, name)
                start = _swapmc_start(st, t)
            else:
                start = _equilibrate_into(st, t)
        summary.update(**_swapmc_summary(st), preparation=f"swap MC at phi_g = {t['phi_g']}")

    # -- quench
    if st.has_run("quench"):
        _check_quench(st, t, start)  # (the start is known now also for a swap-MC preparation)
    if st.has_run("quench") and st.run_attrs("quench").get("complete"):
        q = st.run_attrs("quench")["result"]
        p0_pack = st.read_run_packing("quench", "p0")
    else:
        # (stored by quench itself; an unfinished one resumes from its last checkpoint, or starts
        # again when it has none)
        ck = {} if t["quench_checkpoint_every"] is None else dict(checkpoint_every=int(t["quench_checkpoint_every"]))
        with _quench_budget_note(st, t):
            search = _shared_search(st, t, start) if t["shared_jamming"] else None
            res = quench(start, t["p0"], k_v=t["k_v"], tol=t["tol"], dphi0=t["dphi0"], dphi_min=t["dphi_min"],
                         dphi_p=t["dphi_p"], store=st, run="quench", resume=True, search=search, **ck,
                         **_quench_budget(t))
        q, p0_pack = res.summary(), res.packing
    summary.update(phi_j=q["phi_j"], phi0=q["phi0"], pressure=q["pressure"], z_nonrattler=q["z_nonrattler"])

    # -- AQS shear (resumes by itself from the store)
    from .lammps_runtime import FireParams, NotConvergedError
    from .shear.checkpoints import ResumeMismatchError

    try:
        sh = aqs(p0_pack, t["max_strain"], t["step"], store=st, run="shear", resume=True, **_aqs_kw(t))
    except ResumeMismatchError as exc:
        exc.add_note(f"{st.path}: its swap MC and quench are kept; to shear this sample again from its start: "
                     f"`granshear discard {st.path} shear`, then start the run again (docs/reliability.md)")
        raise
    except NotConvergedError as exc:
        if "budget maxiter" in str(exc) and t["aqs_minimizer"] is None:
            now = t["aqs_maxiter"] or FireParams.maxiter
            exc.add_note(f"{st.path}: the steps before are stored; the same call fails the same way (the path is "
                         f"deterministic from the sample's checkpoint). Resume it with a larger budget, task key "
                         f"aqs_maxiter (now {now}; a scene: --set aqs_maxiter={10 * now}): a budget is not physics, "
                         "every converged step stays bit for bit the same (docs/reliability.md)")
        raise
    summary.update(stress_max=float(np.max(sh.stress)), n_steps=int(sh.n_steps))
    # NOTE: cpu_time (this process, LAMMPS included: it runs in-process) beside wall_time, which
    # on a shared machine measures the load as much as the work (both: this call only, not the
    # part of a resumed sample done before)
    summary["wall_time"] = time.perf_counter() - t0
    summary["cpu_time"] = time.process_time() - c0
    st.finish_run("sample", summary)
    return summary


# NOTE: cost model of one sample, a table of costs measured here (2-core VM, 2 workers, i.e.
# loaded wall times) interpolated log-log in N (beyond the largest N measured: the slope of
# the last two points; the paper's N = 8000 is an extrapolation). Sources, read back with
# benchmarks/measured_costs.py (results/measured_costs.json) or from the fidelity atlas
# (benchmarks/results/aqs_fidelity.json, 12 samples per P0 to eps = 0.2):
#   AQS s/step near jamming (P0 < 1): N = 128 0.21 (atlas, any step 5e-4 ... 2e-3), N = 500 1.4
#     (fig3 `local`, 2e-3, 0.8-2.0 falling with phi_g), N = 1000 5.7 (the central run: the 9
#     near-jamming samples finished by 2026-12-17 00:30 UTC, whole curves to eps = 0.25 in steps
#     of 5e-4: 4.9 s per step on average, per-sample means 3.2-6.9 s, i.e. 5.7 s at TABLE_STEP by
#     STEP_EXPONENT). NOTE: the first figure (~15 s, from the first 13-110 steps of seed 0) was
#     3x too high: unjammed states are the expensive ones (FIRE needs 2e4-4e5 iterations per step
#     there, the atlas' N = 1000 cost column 47-84 s per step over eps <= 0.002), but they are
#     0-10 % of a whole curve's steps (27-38 % of its cost);
#   AQS s/step over-compressed: N = 128 0.12 (atlas), N = 500 0.20 (fig3 `local`), N = 1000 1.8
#     (central run, 4 samples to eps = 0.25, 2e-3: 1.5-2.1);
#   per-step cost ~ step^0.1 (atlas: a 1e-4 step costs 0.73-0.77 of a 2e-3 one, 5e-4 and 1e-3
#     the same within noise), so the cost per unit strain goes as step^-0.9 (at N = 1000 the
#     cost column suggests a steeper step^0.4: unjamming-dominated, one state);
#   quench s/minimisation: N = 128 0.19 (quickstart), N = 500 0.16 (fig3 `local`), N = 1000 1.4
#     (central run, 8 quenches, 0.9-1.8; 490-990 minimisations);
#   swap MC 1.0-4.6e-7 s per particle-sweep, falling with phi (SWAP_SECONDS_PER_PARTICLE_SWEEP;
#     until 2026-12-25 a constant 3e-7, 2.5x too dear at phi >= 0.64); a min_tau chain runs
#     MIN_TAU_SWEEPS_FACTOR x its first chunk (tuning, top-up, the stationarity chunk).
#   Refitted 2026-12-17 to the 40 samples of seeds 0-4 of the central run (benchmarks/
#   measured_costs.py runs/fig3_central): near jamming 5.74 s per 5e-4 step over 20 whole curves
#   (3.2-8.4 per sample; 6.6 at TABLE_STEP), over-compressed 1.44 s per 2e-3 step (24 curves,
#   0.6-3.3), quench 1.29 and 1.21 s per minimisation (near jamming, P0 = 10); with the jamming
#   search counted from phi_g to `estimated_phi_j` (it was counted to 0.655, 2.3x too few
#   minimisations at phi_g = 0.64) the model gave 40 core-hours for the central preset against
#   ~46 measured.
#   Refitted again 2026-12-17 13:15 UTC to the whole finished central run (64 samples, 8 per
#   group, `benchmarks/measured_costs.py runs/fig3_central`): near jamming 4.74 s per 5e-4 step
#   over 32 whole curves (1.25-8.4 per sample; 5.45 at TABLE_STEP), over-compressed 1.27 s per
#   2e-3 step (32 curves, 0.40-3.3), quench 1.03 and 1.08 s per minimisation (near jamming,
#   P0 = 10): the model gives 39.1 core-hours for the central preset against 38.2 measured (the
#   40-sample table gave 46.5: the later samples ran faster per step).
#   A shared jamming search (task key shared_jamming) is costed once per preparation
#   (`estimate_prep_seconds`), its minimisations at the same table: the central run's P0 = 1e-2
#   quenches, the search and 5-8 minimisations more, took 1.03 s per minimisation on average
#   (0.18-3.9: the load); its P0 = 10 quenches' compression ~1.2-1.7 (benchmarks/
#   bench_shared_jamming.py, docs/aqs_fidelity.md "One jamming search per (phi_g, seed)").
AQS_SECONDS_PER_STEP = {
    "near_jamming": {128: 0.21, 500: 1.4, 1000: 5.45},
    "over_compressed": {128: 0.12, 500: 0.20, 1000: 1.27},
}
QUENCH_SECONDS_PER_MINIMIZATION = {128: 0.19, 500: 0.16, 1000: 1.05}
#: J-point of random (unannealed) starts in 3D (Jin et al.; tests/test_quench.py)
PHI_J_RANDOM = 0.655
#: per-step AQS cost ~ step^STEP_EXPONENT (fidelity atlas, N = 128)
STEP_EXPONENT = 0.1
#: the steps the AQS table is for
TABLE_STEP = 2e-3
#: a min_tau preparation's sweeps over its first chunk (central run, N = 1000: 1.33-1.49)
MIN_TAU_SWEEPS_FACTOR = 1.45
#: swap MC's wall time per particle-sweep at N = 1000 (window 0.2, measurements included; one core
#: of the loaded 2-core VM), median of the chains of benchmarks/results/swapmc_deep*.json: dearer
#: at low phi, where particles leave their neighbour lists more often (list refreshes)
SWAP_SECONDS_PER_PARTICLE_SWEEP = {0.60: 4.4e-7, 0.62: 2.5e-7, 0.63: 2.15e-7, 0.64: 1.24e-7, 0.65: 1.16e-7,
                                   0.655: 1.35e-7, 0.66: 1.02e-7}


def swap_seconds_per_particle_sweep(phi: float) -> float:
    """`SWAP_SECONDS_PER_PARTICLE_SWEEP` interpolated linearly in phi, its end values beyond."""
    ks = sorted(SWAP_SECONDS_PER_PARTICLE_SWEEP)
    return float(np.interp(float(phi), ks, [SWAP_SECONDS_PER_PARTICLE_SWEEP[k] for k in ks]))


#: growth of a step's (or a minimisation's) cost with N beyond the largest N measured: FIRE
#: needs ~sqrt(condition number) iterations, the lowest non-zero Hessian eigenvalue falls as
#: L^-2 ~ N^(-2/3) in 3D (N^(1/3) iterations), and one iteration costs ~N: N^(4/3). A lower
#: bound near jamming, where the measured growth from N = 500 to 1000 was steeper.
EXTRAPOLATION_EXPONENT = 4.0 / 3.0


def _loglog(table: dict, n: float) -> float:
    """``table`` (N -> value) interpolated linearly in log N, log value; below its range the
    slope of the two smallest points, above it N^EXTRAPOLATION_EXPONENT from the largest."""
    ns = sorted(table)
    if n >= ns[-1] or len(ns) == 1:
        return float(table[ns[-1]] * (n / ns[-1]) ** (EXTRAPOLATION_EXPONENT if n > ns[-1] else 0.0))
    i = int(np.clip(np.searchsorted(ns, n) - 1, 0, len(ns) - 2))
    a, b = ns[i], ns[i + 1]
    slope = np.log(table[b] / table[a]) / np.log(b / a)
    return float(table[a] * (n / a) ** slope)


def estimated_phi_j(phi_g: Optional[float]) -> float:
    """phi_j that the quench of a state equilibrated at ``phi_g`` reaches (None: a random start):
    the central run's J-line at N = 1000 (0.6680, 0.6766, 0.6817, 0.6874 at phi_g = 0.60, 0.62,
    0.63, 0.64; least squares 0.6676 + 0.481 (phi_g - 0.60)), never below `PHI_J_RANDOM`. The
    jamming search steps ``dphi0`` from phi_g up to it: what its minimisations cost."""
    if phi_g is None:
        return PHI_J_RANDOM
    return max(PHI_J_RANDOM, 0.6676 + 0.481 * (float(phi_g) - 0.60))


def estimate_prep_seconds(task: dict) -> float:
    """Rough single-core cost (s) of the swap-MC preparation of ``task`` (0 for a random start)."""
    t = dict(SAMPLE_DEFAULTS)
    t.update(task)
    search = (_search_minimizations(t) * _loglog(QUENCH_SECONDS_PER_MINIMIZATION, t["n"])
              if t.get("shared_jamming") else 0.0)  # (the jamming search made once, in the preparation)
    if t["phi_g"] is None:
        return search
    sweeps = t["sweeps"] * (MIN_TAU_SWEEPS_FACTOR if t.get("min_tau") is not None else 1.2)
    return sweeps * swap_seconds_per_particle_sweep(t["phi_g"]) * t["n"] + search


def _search_minimizations(t: dict) -> float:
    """The cost model's minimisations of the jamming search: dphi0 steps from the start to
    `estimated_phi_j`, plus ~60 for the halving to dphi_min."""
    phi_from = t["phi_start"] if t["phi_g"] is None else t["phi_g"]
    return max(0.0, estimated_phi_j(t["phi_g"]) - phi_from) / t["dphi0"] + 60


#: wall time of an AQS step with ``aqs_minimizer`` relative to the paper's FIRE on the same
#: steps (regime -> {N: factor}, interpolated like the tables above; minimisers not listed: 1).
#: Measured side by side (docs/minimisers.md): near jamming, N = 128: 0.45 (the atlas, plbfgs
#: against FIRE both at delta eps = 5e-4: 0.10-0.14 against 0.23-0.31 of the reference);
#: N = 1000: 0.55 at delta eps = 1e-4 on the steps it converges on (1.8x; one step in six fell
#: back to FIRE, which made that chain even), 0.3 on delta eps = 5e-4 steps that unjam (with
#: SuperLU; CHOLMOD halves an iteration's cost) -> 0.5. Over-compressed: N = 1000: 1.4 (0.71x
#: FIRE's speed); N = 128: 1.0 (not measured apart from the atlas' 5e-4 rows: assumed even).
#: "fire-plbfgs-unjammed": NOT YET MEASURED at the sizes of the table -> FIRE's cost (1.0): its
#: jammed steps are FIRE's very steps, so over-compressed samples (which never unjam) cost exactly
#: FIRE's; near jamming the issue's N = 1000 figures (unjammed steps ~half of FIRE's AQS cost, plbfgs
#: ~3x cheaper on them) project ~0.65, to be certified (>= 1.5x cheaper per curve, docs/minimisers.md)
#: before it replaces 1.0 here. N = 256 side by side: benchmarks/results/minimizer_switch.md.
AQS_MINIMIZER_FACTOR = {
    "plbfgs": {"near_jamming": {128: 0.45, 1000: 0.5}, "over_compressed": {128: 1.0, 1000: 1.4}},
    "fire-plbfgs-unjammed": {"near_jamming": {128: 1.0, 1000: 1.0}, "over_compressed": {128: 1.0, 1000: 1.0}},
}


def aqs_seconds_per_step(n: int, p0: float, step: float, minimizer: Optional[str] = None) -> float:
    """Measured-table estimate of one AQS step's wall time (s, one loaded core) with the paper's
    FIRE, or with ``minimizer`` (a name of `granshear.minimizers.MINIMIZERS`) by
    `AQS_MINIMIZER_FACTOR`."""
    regime = "near_jamming" if p0 < 1 else "over_compressed"
    t = _loglog(AQS_SECONDS_PER_STEP[regime], n) * (step / TABLE_STEP) ** STEP_EXPONENT
    factor = AQS_MINIMIZER_FACTOR.get(minimizer, {}).get(regime)
    if factor:
        ns = sorted(factor)
        t *= factor[ns[0]] if n <= ns[0] else factor[ns[-1]] if n >= ns[-1] else float(
            np.interp(np.log(n), np.log(ns), [factor[k] for k in ns]))
    return t


def estimate_sample_seconds(task: dict) -> float:
    """Rough single-core cost (s) of `sample_task` for ``task`` (keys of SAMPLE_DEFAULTS), from
    the measured table above; a task with a shared preparation (``prep``) does not count it
    (see `estimate_prep_seconds`), nor, with ``shared_jamming``, its quench's jamming search
    (which that preparation makes). Adaptive steps (``max_step``) are costed as fixed ``step``
    (near jamming that is what they cost; over-compressed states save more); ``aqs_minimizer``
    by `AQS_MINIMIZER_FACTOR` (the quench stays FIRE)."""
    t = dict(SAMPLE_DEFAULTS)
    t.update(task)
    n = t["n"]
    swap = 0.0 if t["prep"] else estimate_prep_seconds(t)
    # (shared_jamming: the jamming search is the preparation's, `estimate_prep_seconds`)
    n_min = ((0.0 if t.get("shared_jamming") else _search_minimizations(t))
             + (0.03 * min(1.0, t["p0"] / 10) ** 0.5) / t["dphi_p"])
    quench = n_min * _loglog(QUENCH_SECONDS_PER_MINIMIZATION, n)
    aqs = (t["max_strain"] / t["step"]) * aqs_seconds_per_step(n, t["p0"], t["step"], t.get("aqs_minimizer"))
    return swap + quench + aqs
