"""Benchmark: the AQS fidelity atlas (issue 15, part 1) -- what the strain step, the minimiser
tolerance and the minimiser do to the Fig. 3 observables, against what they cost.

Same prepared states for every variant: swap MC at phi_g (restricted swaps, `granshear.swapmc`)
-> compression quench to P0 (`granshear.quench.quench`) -> AQS shear (`granshear.shear.aqs`,
public API only) by every variant of `VARIANTS`; the reference is the paper's protocol
(Methods: delta eps = 1e-4, FIRE, mean residual force per particle < 1e-11).

    python benchmarks/bench_aqs_fidelity.py run                 # simulate (resumable, Dask, 1 worker)
    python benchmarks/bench_aqs_fidelity.py run --until 0.02    # only the phases up to eps = 0.02
    python benchmarks/bench_aqs_fidelity.py cost1000            # the N = 1000 cost column
    python benchmarks/bench_aqs_fidelity.py analyse             # JSON + PNG + docs/data from what is stored

Stores (gitignored) under ``--out`` (default benchmarks/results/aqs_fidelity/): ``states/`` one
per (phi_g, seed) with runs ``swapmc``, ``quench_P<p0>``; ``shear/<p0>_<phi_g>_<seed>/<variant>.h5``
one per (p0, phi_g, seed, variant) with runs ``seg0, seg1, ...``: the strain range is covered in
segments (breadth first over all samples and variants, `PHASES`), each an `aqs` run from the
final packing of the previous one, so a run cut short anywhere leaves every variant covering a
common range, and a killed run resumes (``resume=True``) where it stopped. The LAMMPS force
evaluations are read from each segment's LAMMPS log (``evals.json`` next to the store).
Analysis: `aqs_fidelity_metrics` (benchmarks/), tested in tests/test_aqs_fidelity.py.
"""
from __future__ import annotations

import argparse
import inspect
import json
import os
import re
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "aqs_fidelity"

# ---------------------------------------------------------------------- variants
from granshear.shear import aqs  # noqa: E402  (public API only)

HAS_MAX_STEP = "max_step" in inspect.signature(aqs).parameters
HAS_LOG_PATH = "log_path" in inspect.signature(aqs).parameters


def _name(v: dict) -> str:
    s = f"{v['minimizer']}_d{v['step']:g}_t{v['tol']:g}" + (f"_h{v['halt']:g}" if v.get("halt") else "")
    return s if v["controller"] == "fixed" else f"{v['controller']}_{s}_m{v['max_step']:g}"


def _v(step, tol=1e-11, minimizer="fire", group="main", controller="fixed", **kw):
    d = dict(step=step, tol=tol, minimizer=minimizer, controller=controller, group=group, **kw)
    d["name"] = _name(d)
    return d


# NOTE: groups, by the strain range they cover (their own levels in PHASES): "main" = the
# reference, the step variants and the adaptive controller, to the stress peak and beyond;
# "mid" (delta eps = 2e-4: 0.46x the reference's cost) and "coarse" (tol and CG at 2e-3) stop at
# eps = 0.01, where the tol/CG question was settled (same curves as FIRE at 1e-11); "fine" = the
# tolerance and CG variants at the finest step, each as costly as the reference or more (CG: ~2x
# the wall time of FIRE here), over the shortest range.
VARIANTS = [
    _v(1e-4), _v(2e-4, group="mid"), _v(5e-4), _v(1e-3), _v(2e-3),
    _v(2e-3, tol=1e-10, group="coarse"), _v(2e-3, tol=1e-9, group="coarse"), _v(2e-3, minimizer="cg", group="coarse"),
    _v(1e-4, tol=1e-10, group="fine"), _v(1e-4, tol=1e-9, group="fine"), _v(1e-4, minimizer="cg", group="fine"),
    _v(1e-4, controller="adaptive", max_step=2e-3), _v(1e-4, controller="adaptive", max_step=5e-4),
    # issue 14: early stop of certainly-unjammed states (E/N < 1e-20 <=> P ~< 1e-9, below the
    # unjamming criterion P < 1e-8), near jamming only
    _v(1e-4, halt=1e-20, group="halt"),
    # looser tolerances than the paper's at its step (issue 14: FIRE's last digits are ~1/3 of its
    # iterations near jamming), over eps <= 0.01 at both P0
    _v(1e-4, tol=1e-8, group="tol"), _v(1e-4, tol=1e-7, group="tol"), _v(1e-4, tol=1e-6, group="tol"),
    # the two savings together: adaptive steps with a looser tolerance
    _v(1e-4, tol=1e-6, controller="adaptive", max_step=2e-3, group="combo"),
    _v(1e-4, tol=1e-7, controller="adaptive", max_step=5e-4, group="combo"),
    # issue 14: the preconditioned L-BFGS minimiser (granshear.plbfgs) at the paper's step and at
    # the central run's near-jamming step, against the paper's FIRE from the same states
    _v(1e-4, minimizer="plbfgs", group="plbfgs"), _v(5e-4, minimizer="plbfgs", group="plbfgs"),
]
REFERENCE = VARIANTS[0]["name"]  # delta eps = 1e-4, tol 1e-11, FIRE: the paper's protocol


def active_variants(verbose=True):
    out = []
    for v in VARIANTS:
        if v["controller"] == "adaptive" and not HAS_MAX_STEP:
            if verbose:
                print(f"note: granshear.shear.aqs has no max_step yet: variant {v['name']} skipped", flush=True)
            continue
        out.append(v)
    return out


#: the plbfgs settings the atlas' group "plbfgs" was run with (2026-12-16)
PLBFGS_AS_RUN = dict(plbfgs_solver="superlu", plbfgs_memory=100)


def aqs_kwargs(v: dict) -> dict:
    """Keyword arguments of `granshear.shear.aqs` for variant ``v`` (besides packing, max_strain)."""
    kw = dict(step=v["step"], minimizer=v["minimizer"], tol=v["tol"])
    if v["minimizer"] == "plbfgs":
        # NOTE: the group "plbfgs" was run with SuperLU and memory 100, the settings then; its
        # stored runs resume (and compare) with them, not with today's defaults (CHOLMOD, memory
        # 50: the same minima, ~2x faster, another path at some plastic events;
        # benchmarks/bench_plbfgs_solvers.py)
        kw.update(PLBFGS_AS_RUN, **{k: v[k] for k in PLBFGS_AS_RUN if k in v})
    if v["controller"] == "adaptive":
        kw["max_step"] = v["max_step"]
    if v.get("halt"):
        kw["halt_energy_per_particle"] = v["halt"]
    return kw


# Phases, in the order they run: (p0, group, strain reached), or ("cost1000",) for the N = 1000
# cost column. Every level is a multiple of 2e-3 (the coarsest step) so every variant lands on
# it exactly. NOTE: breadth first and cheap first, measured on the loaded 2-core machine (one
# worker got ~35-50 % of a core): the step variants at both P0 first, the finest-step tol/CG
# variants (each >= the reference's cost) over shorter ranges, then the longer strains.
PHASES = [
    (10.0, "main", 0.004), (10.0, "mid", 0.004), (10.0, "coarse", 0.004),
    (1e-2, "main", 0.004), (1e-2, "mid", 0.004), (1e-2, "coarse", 0.004),
    (10.0, "main", 0.01), (10.0, "mid", 0.01), (10.0, "coarse", 0.01),
    (1e-2, "main", 0.01), (1e-2, "mid", 0.01), (1e-2, "coarse", 0.01),
    (1e-2, "fine", 0.002), (10.0, "fine", 0.004), (1e-2, "halt", 0.004), (1e-2, "halt", 0.01),
    (10.0, "tol", 0.004), (10.0, "tol", 0.01), (1e-2, "tol", 0.004), (1e-2, "tol", 0.01),
    (10.0, "combo", 0.004), (10.0, "combo", 0.01), (1e-2, "combo", 0.004), (1e-2, "combo", 0.01),
    (1e-2, "plbfgs", 0.004), (10.0, "plbfgs", 0.004), (1e-2, "plbfgs", 0.01), (10.0, "plbfgs", 0.01),
    # to the stress peak (N = 500: eps ~ 0.1-0.2), the cheap P0 = 10 first
    (10.0, "main", 0.02), (10.0, "main", 0.05), (10.0, "main", 0.1), (10.0, "main", 0.15), (10.0, "main", 0.2),
    (1e-2, "main", 0.02), (1e-2, "main", 0.04), (1e-2, "main", 0.06), (1e-2, "main", 0.1), (1e-2, "main", 0.15),
    (1e-2, "main", 0.2),
    ("cost1000",),
]

DEFAULTS = dict(n=128, d=3, phi_g=[0.62, 0.64], p0=[1e-2, 10.0], samples=6, sweeps=300000, swap_window=0.2,
                k_v=1e3, dphi0=1e-4, dphi_min=1e-6, dphi_p=1e-4, tol_quench=1e-11)


def sample_key(p0, phi_g, seed):
    return f"P{p0:g}_phig{phi_g:g}_s{seed}"


def state_path(out, phi_g, seed):
    return Path(out) / "states" / f"phig{phi_g:g}_s{seed}.h5"


def variant_path(out, p0, phi_g, seed, vname):
    return Path(out) / "shear" / sample_key(p0, phi_g, seed) / f"{vname}.h5"


# ---------------------------------------------------------------------- tasks (run on Dask workers)
def state_task(t: dict) -> dict:
    """Swap MC at phi_g, then one quench per P0 into ``states/phig<phi_g>_s<seed>.h5`` (resumable)."""
    from granshear.quench import quench, store_quench
    from granshear.store import Store
    from granshear.swapmc import equilibrate

    st = Store(t["path"])
    t0 = time.perf_counter()
    if st.has_run("swapmc") and st.run_attrs("swapmc").get("complete"):
        start = st.read_packing("swapmc")
    else:
        start = equilibrate(t["n"], t["d"], t["phi_g"], t["sweeps"], seed=t["seed"], swap_window=t["swap_window"],
                            store=st, run_name="swapmc", checkpoint_every=max(10, t["sweeps"] // 100 // 10 * 10),
                            resume=True).packing
    out = dict(key=t["key"], swap_s=time.perf_counter() - t0)
    for p0 in t["p0"]:
        run = f"quench_P{p0:g}"
        if st.has_run(run) and st.run_attrs(run).get("complete"):
            continue
        t1 = time.perf_counter()
        q = quench(start, p0, k_v=t["k_v"], tol=t["tol_quench"], dphi0=t["dphi0"], dphi_min=t["dphi_min"],
                   dphi_p=t["dphi_p"])
        store_quench(st, run, start, q, overwrite=True)
        out[f"quench_P{p0:g}_s"] = time.perf_counter() - t1
    st.close()
    return out


_EVAL_RE = re.compile(r"Iterations, force evaluations\s*=\s*(\d+)\s+(\d+)")


def _lammps_counts(log: Path):
    """(iterations, force evaluations) summed over every minimisation in a LAMMPS log."""
    if not log.exists():
        return 0, 0
    it = ev = 0
    for m in _EVAL_RE.finditer(log.read_text(errors="replace")):
        it += int(m.group(1))
        ev += int(m.group(2))
    return it, ev


def shear_task(t: dict) -> dict:
    """Shear one state with one variant through the segments ``t['levels']`` (resumable): segment k
    is the `aqs` run ``seg<k>`` from the final packing of ``seg<k-1>`` to ``levels[k]``."""
    from granshear.lammps_runtime import NotConvergedError
    from granshear.store import Store

    path = Path(t["path"])
    path.parent.mkdir(parents=True, exist_ok=True)
    side = path.with_suffix(".evals.json")
    info = json.loads(side.read_text()) if side.exists() else {}
    if info.get("failed"):
        return dict(key=t["key"], failed=info["failed"])
    src = Store(t["state"], create=False)
    packing = src.read_run_packing(f"quench_P{t['p0']:g}", "p0")
    st = Store(path)
    levels = t["levels"]
    done = 0
    for k, level in enumerate(levels):
        run = f"seg{k}"
        if k > 0:
            packing = st.read_run_packing(f"seg{k - 1}", "final")
        if st.has_run(run) and st.run_attrs(run).get("complete"):
            done = level
            continue
        log = path.parent / f"lmp_{path.stem}_{run}_{os.getpid()}_{int(time.time())}.log"
        kw = dict(aqs_kwargs(t["variant"]), k_v=t["k_v"], store=st, run=run, resume=True)
        if HAS_LOG_PATH:
            kw["log_path"] = log
        try:
            aqs(packing, level, **kw)
        except NotConvergedError as exc:
            info["failed"] = f"{run}: {exc}"
            side.write_text(json.dumps(info))
            st.close()
            return dict(key=t["key"], failed=info["failed"])
        finally:
            it, ev = _lammps_counts(log)
            if it:
                info.setdefault("lammps", []).append([run, it, ev])
                side.write_text(json.dumps(info))
            if log.exists():
                log.unlink()
        done = level
    st.close()
    return dict(key=t["key"], reached=done)


# ---------------------------------------------------------------------- driver
def _run_all(fn, tasks, client):
    if client is None:
        return [fn(t) for t in tasks]
    futs = [client.submit(fn, t, key=f"fid-{t['key']}-{os.getpid()}-{time.time_ns()}", pure=False) for t in tasks]
    return client.gather(futs)


def levels_for(p0, group, until=None):
    lv = sorted({ph[2] for ph in PHASES if len(ph) == 3 and ph[0] == p0 and ph[1] == group})  # may be empty
    return [x for x in lv if until is None or x <= until + 1e-12]


def cmd_run(args):
    out = Path(args.out)
    p = dict(DEFAULTS, n=args.n, samples=args.samples, phi_g=args.phi_g, p0=args.p0, sweeps=args.sweeps)
    (out / "states").mkdir(parents=True, exist_ok=True)
    pf = out / "params.json"
    record = dict(p)
    if pf.exists():   # another P0 into the same folder (same states): the record (which `analyse`
        old = json.loads(pf.read_text())   # reads) keeps every P0 run there; this run shears p["p0"] only
        if all(old.get(k) == p[k] for k in p if k != "p0"):
            record["p0"] = sorted(set(old.get("p0", [])) | set(p["p0"]))
    pf.write_text(json.dumps(dict(record, phases=PHASES, variants=VARIANTS), indent=1))
    client = None
    if args.workers > 0:
        from granshear.ensemble import make_client

        client = make_client(n_workers=args.workers)
    variants = active_variants()
    t0 = time.perf_counter()
    try:
        states = [dict(p, key=f"phig{pg:g}_s{s}", phi_g=pg, seed=s, path=str(state_path(out, pg, s)))
                  for pg in p["phi_g"] for s in range(p["samples"])]
        for r in _run_all(state_task, states, client):
            print("state", r, flush=True)
        for ph in PHASES:
            if ph == ("cost1000",):
                if args.cost1000:
                    t1 = time.perf_counter()
                    cmd_cost1000(args, client)
                    print(f"[{time.strftime('%H:%M:%S')}] cost1000: {time.perf_counter() - t1:.0f} s", flush=True)
                continue
            p0, group, level = ph
            if p0 not in p["p0"] or (args.until is not None and level > args.until + 1e-12) or (
                    args.groups and group not in args.groups):
                continue
            tasks = []
            for v in variants:
                if v["group"] != group:
                    continue
                lv = [x for x in levels_for(p0, group) if x <= level + 1e-12]
                for pg in p["phi_g"]:
                    for s in range(p["samples"]):
                        tasks.append(dict(key=f"{sample_key(p0, pg, s)}_{v['name']}", p0=p0, phi_g=pg, seed=s,
                                          variant=v, levels=lv, k_v=p["k_v"],
                                          state=str(state_path(out, pg, s)),
                                          path=str(variant_path(out, p0, pg, s, v["name"]))))
            t1 = time.perf_counter()
            res = _run_all(shear_task, tasks, client)
            bad = [r for r in res if r.get("failed")]
            print(f"[{time.strftime('%H:%M:%S')}] phase P0 = {p0:g} {group} to eps = {level:g}: {len(tasks)} runs, "
                  f"{time.perf_counter() - t1:.0f} s ({time.perf_counter() - t0:.0f} s in all); failed: {bad}",
                  flush=True)
    finally:
        from granshear.ensemble import close_client

        close_client(client)


def _cached_state(out: Path, p0: float):
    """A quenched N = 1000 packing at P0 made by benchmarks/make_minimiser_packings.py (random
    start at phi = 0.62, the paper's quench), stored as the run quench_P<p0> of a state store."""
    from granshear.packing import Packing
    from granshear.store import Store

    npz = ROOT / "runs" / "minimisers_cache" / f"q_n1000_d3_p{p0:g}_s0.npz"
    path = out / f"state_cached_P{p0:g}.h5"
    st = Store(path)
    run = f"quench_P{p0:g}"
    if not (st.has_run(run) and st.run_attrs(run).get("complete")):
        if not npz.exists():
            return None
        z = np.load(npz)
        pk = Packing(positions=z["positions"], diameters=z["diameters"], box=z["box"], tilt=z["tilt"])
        st.create_run(run, "quench", dict(source=str(npz.relative_to(ROOT))), overwrite=True)
        st.finish_run(run, dict(phi_j=float(z["phi_j"]), pressure=float(z["pressure"])), snapshots={"p0": pk})
    st.close()
    return path


def _range_1000(args, v):
    """Strain range of the N = 1000 cost run of variant v: at least one step (and, for the
    adaptive controller, at least max_step: it refuses a path shorter than that)."""
    return max(args.strain_1000, v["step"], v.get("max_step") or 0.0)


def cmd_cost1000(args, client=None):
    """Cost column at N = 1000: one state, every variant over eps 0 .. max(strain_1000, step) (fixed-step
    runs; the first steps, where the packing unjams near P0 = 1e-2). The state: the cached
    quenched packing of the minimiser benchmark if it exists (random start), else swap MC at
    phi_g = 0.62 (sweeps_1000) -> quench."""
    from granshear.store import Store

    out = Path(args.out) / "n1000"
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for p0 in args.p0_1000:
        state = _cached_state(out, p0)
        source = "cached random-start quench (runs/minimisers_cache)"
        if state is None:
            t = dict(DEFAULTS, n=1000, phi_g=0.62, seed=0, p0=[p0], sweeps=args.sweeps_1000, key="n1000",
                     path=str(out / "state_phig0.62_s0.h5"))
            print("state", _run_all(state_task, [t], client)[0], flush=True)
            state, source = Path(t["path"]), f"swap MC phi_g = 0.62, {args.sweeps_1000} sweeps, quench"
        tasks = [dict(key=f"n1000_P{p0:g}_{v['name']}", p0=p0, variant=v, levels=[_range_1000(args, v)],
                      k_v=DEFAULTS["k_v"], state=str(state), path=str(out / f"P{p0:g}_{v['name']}.h5"))
                 for v in active_variants(verbose=False)]
        for v, r in zip(active_variants(verbose=False), _run_all(shear_task, tasks, client)):
            path = out / f"P{p0:g}_{v['name']}.h5"
            lg = Store(path, create=False).read_log("seg0") if not r.get("failed") else None
            row = dict(p0=p0, n=1000, variant=v["name"], strain=_range_1000(args, v), failed=r.get("failed"),
                       state=source)
            if lg is not None:
                e = float(lg["strain"][-1] - lg["strain"][0])
                row.update(minimizations_per_strain=(len(lg["strain"]) - 1) / e,
                           iterations_per_strain=float(np.sum(lg["iterations"])) / e,
                           seconds_per_strain=float(np.sum(lg["wall_time"][1:])) / e,
                           seconds_per_step=float(np.mean(lg["wall_time"][1:])),
                           pressure_end=float(lg["pressure"][-1]))
            rows.append(row)
            print(row, flush=True)
    (out / "cost1000.json").write_text(json.dumps(rows, indent=1))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="simulate (resumable)")
    r.add_argument("--out", default=str(OUT))
    r.add_argument("--workers", type=int, default=1, help="Dask LocalCluster workers (0: in this process)")
    r.add_argument("--n", type=int, default=DEFAULTS["n"])
    r.add_argument("--samples", type=int, default=DEFAULTS["samples"])
    r.add_argument("--phi-g", type=float, nargs="+", default=DEFAULTS["phi_g"])
    r.add_argument("--p0", type=float, nargs="+", default=DEFAULTS["p0"])
    r.add_argument("--sweeps", type=int, default=DEFAULTS["sweeps"], help="swap-MC production sweeps per state")
    r.add_argument("--until", type=float, default=None, help="run only the phases up to this strain")
    r.add_argument("--no-cost1000", dest="cost1000", action="store_false", help="skip the N = 1000 cost phase")
    r.add_argument("--groups", nargs="+", default=None,
                   help="run only these variant groups (main, mid, coarse, fine, halt, tol, combo; default all)")
    c = sub.add_parser("cost1000", help="cost column at N = 1000")
    c.add_argument("--out", default=str(OUT))
    for q in (r, c):
        q.add_argument("--p0-1000", type=float, nargs="+", default=[1e-2])
        q.add_argument("--sweeps-1000", type=int, default=30000)
        q.add_argument("--strain-1000", type=float, default=0.001, help="strain range (at least one step)")
    a = sub.add_parser("analyse", help="JSON, charts and docs data from the stores")
    a.add_argument("--out", default=str(OUT))
    a.add_argument("--json", default=str(ROOT / "benchmarks" / "results" / "aqs_fidelity.json"))
    a.add_argument("--data", default=str(ROOT / "docs" / "data" / "aqs_fidelity"))
    a.add_argument("--no-doc", dest="doc", action="store_false",
                   help="do not rewrite the tables of docs/aqs_fidelity.md (another --out, e.g. the N = 256 rows)")
    args = ap.parse_args(argv)
    if args.cmd == "run":
        cmd_run(args)
    elif args.cmd == "cost1000":
        cmd_cost1000(args)
    else:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from aqs_fidelity_report import analyse

        analyse(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
