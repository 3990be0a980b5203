"""Benchmark: tau_alpha(phi) and the equilibrium Z(phi) of swap MC at the deepest annealing,
each chain judged by the settled-v2 rule (granshear.swapmc.rule; docs/swapmc.md).

For every phi and chain seed: `equilibrate_until(n, 3, phi, min_tau, seed, rule='settled-v2',
swap_window=0.2)` from the grown state, stored (and resumed) in <work>/phi<phi>.h5 run
``chain<seed>``. Per chain: passed or refused (the verdict's reasons), the settling sweep,
tau_alpha after settling (the largest of the settled window's chunks, and each chunk's), Z of
the settled window with its blocking error against BMCSL, sweeps and wall time (the chunks'
own), seconds per particle-sweep, and the final state's bond order (`granshear.analysis.BondOrder`:
global Q_6 and the ten Wolde solid fraction; a crystal would show). Per phi (chains that passed): Z as the inverse-variance mean
over chains (error: the larger of the combined error and the scatter between chains),
(Z - BMCSL) / error, tau_alpha as the geometric mean over chains and its range.

Writes <out>.json and <out>.png (tau_alpha(phi), log scale; Z(phi) with the BMCSL curve).
``--ladder FROM`` (the compression ladder, docs/swapmc.md): per seed, a chain at each --phi in
increasing order starting from `granshear.swapmc.compress` of the previous rung's final state;
the first rung starts from the last chunk of the swap-MC chain stored in FROM (a path template
with {seed}, e.g. docs/data/fig3_central/prep/prep_phig0.63_s{seed}.h5; read from a copy, never
written). Stores <work>/ladder_phi<phi>_s<seed>.h5, rows with start = 'ladder' (grown starts: 'grown').
Run seeds in parallel processes with --seeds and separate --out; a last call with all seeds reads
every finished chain back from the stores and writes the combined file.

``--estimate-only`` prints the expected cost at --n from a measured cost per particle-sweep
(``--rate``, or the one of a finished <out>.json) and the tau_alpha table below, without running.

    nice -n 5 python benchmarks/bench_swapmc_deep.py            # N = 1000, phi 0.60-0.655, 2 chains: hours
    python benchmarks/bench_swapmc_deep.py --n 100 --phi 0.58 0.60 --first 2000 2000 \\
        --out /tmp/deep_small --work /tmp/deep_small_runs      # a check of the script (minutes)
    python benchmarks/bench_swapmc_deep.py --estimate-only --rate 1.3e-7
"""
from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from granshear.provenance import finite_json
from granshear.store import Store
from granshear.swapmc import equilibrate_until
from granshear.swapmc.pressure import bmcsl

HERE = Path(__file__).resolve().parent
#: tau_alpha (sweeps) at N = 1000, restricted swaps (window 0.2), as measured so far (docs/swapmc.md,
#: the settled-v2 chains of this benchmark at 0.60-0.64; 0.65 and 0.655: lower bounds from aging chains). Sets the first chunk
#: (2 tau_alpha) and max_sweeps (40 tau_alpha) of each phi, and the cost estimate.
TAU_GUESS = {0.58: 5.0e3, 0.60: 1.8e4, 0.62: 8.5e4, 0.63: 1.67e5, 0.64: 5.0e5, 0.65: 1.5e6, 0.655: 3.0e6}
PHI = [0.60, 0.62, 0.63, 0.64, 0.65, 0.655]


def _tau_guess(phi):
    ks = sorted(TAU_GUESS)
    return float(np.exp(np.interp(phi, ks, np.log([TAU_GUESS[k] for k in ks]))))


def _round(x):
    return int(10 * math.ceil(x / 10))


def ladder_source(template: str, seed: int, run: str = "swapmc"):
    """The last chunk's final state of the swap-MC chain stored in ``template.format(seed=seed)``
    (read from a temporary copy: an archived store is never opened for writing)."""
    import shutil
    import tempfile

    src = Path(template.format(seed=seed))
    with tempfile.TemporaryDirectory() as tmp:
        cp = Path(tmp) / src.name
        shutil.copyfile(src, cp)
        st = Store(cp, create=False)
        a = st.run_attrs(run)
        name = a["result"]["chunks"][-1] if a.get("kind") == "swapmc_chain" else run
        return st.read_packing(name), f"{src}:{name}"


def run_chain(args, phi, seed, first, work, start=None, source=None, kind="ladder"):
    # (a ladder's store per seed: the seeds run in parallel processes, one writer per store)
    prefix = {"from_above": "above", "continued_below": "cont_below", "continued_above": "cont_above"}.get(kind, "ladder")
    store = Store(work / (f"{prefix}_phi{phi:.3f}_s{seed}.h5" if start is not None else f"phi{phi:.3f}.h5"))
    tau = _tau_guess(phi)
    max_sweeps = args.max_sweeps or _round(args.max_tau * tau)
    tune = first if start is None else max(2000, _round(first / 5))
    r = equilibrate_until(args.n, 3, phi, args.min_tau, seed=seed, swap_window=args.window, first_sweeps=first,
                          tune_sweeps=tune, max_sweeps=max(max_sweeps, 2 * first + 10), rule="settled-v2",
                          store=store, run_name=f"chain{seed}", start=start)
    v = r.verdict
    ref = float(bmcsl(phi, r.packing.diameters))
    row = dict(phi=phi, seed=seed, n=args.n, start="grown" if start is None else kind, source=source,
               phi_from=None if start is None else start.info.get("phi_from"), passed=r.success, status=r.status, message=r.message,
               reasons=list(v.reasons) if v is not None else [], sweeps=r.sweeps, wall=r.cost_wall_time,
               s_per_particle_sweep=r.cost_wall_time / (r.sweeps * args.n), first_sweeps=first,
               max_sweeps=max(max_sweeps, 2 * first + 10), bmcsl=ref,
               chunks=[dict(sweeps=c["sweeps"], tau_alpha=c["tau_alpha"], z=c["compressibility"],
                            z_err=c["compressibility_error"]) for c in r.chunks])
    if v is not None and v.settled_chunk is not None:
        win = [c["tau_alpha"] for c in r.chunks[v.settled_chunk:]]
        row.update(settled_sweep=v.settled_sweep, settled_chunk=v.settled_chunk, n_tau=v.n_tau,
                   tau_alpha=v.tau_alpha, tau_window=win, tau_ratio=v.tau_ratio, z=v.z, z_err=v.z_err,
                   z_sigma_bmcsl=(v.z - ref) / v.z_err if v.z_err > 0 else None,
                   z_slope_per_tau=v.trend.slope * v.tau_alpha if v.trend else None,
                   z_slope_err_per_tau=v.trend.err * v.tau_alpha if v.trend else None)
    # (a chain whose Z falls below the fluid EOS may be crystallising: the final state's bond order)
    from granshear.analysis import BondOrder

    bo = BondOrder().compute(r.packing)
    row.update(q6_global=bo.global_order, solid_fraction=bo.solid_fraction)
    print(f"phi {phi} seed {seed} ({row['start']}): {r.message[:300]} ({r.sweeps} sweeps, {r.cost_wall_time:.0f} s)", flush=True)
    return row, r.packing


def run_ladder(args, seed, firsts, work):
    """One seed's compression ladder over args.phi (increasing): rows, last final packing."""
    from granshear.swapmc import compress

    cur, source = ladder_source(args.ladder, seed, args.ladder_run)
    rows = []
    for phi, first in sorted(zip(args.phi, firsts)):
        start = compress(cur, phi, seed=seed)
        row, cur = run_chain(args, phi, seed, first, work, start=start, source=source)
        rows.append(row)
        source = f"ladder rung phi = {phi} (seed {seed})"
        if not row["passed"]:  # (a rung that is not in equilibrium is no start for the next)
            print(f"ladder seed {seed} stops at phi {phi}: not equilibrated", flush=True)
            break
    return rows, cur


def summarise(rows):
    out = []
    for phi, start in sorted({(r["phi"], r.get("start", "grown")) for r in rows}):
        mine = [r for r in rows if r["phi"] == phi and r.get("start", "grown") == start]
        ok = [r for r in mine if r["passed"]]
        s = dict(phi=phi, start=start, chains=len(mine), passed=len(ok), bmcsl=mine[0]["bmcsl"])
        if ok:
            z = np.array([r["z"] for r in ok])
            e = np.array([r["z_err"] for r in ok])
            w = 1 / e**2
            zm = float(np.sum(w * z) / np.sum(w))
            err = float(1 / math.sqrt(np.sum(w)))
            if len(ok) > 1:  # (chains that disagree beyond their errors: the scatter counts)
                err = max(err, float(np.std(z, ddof=1) / math.sqrt(len(ok))))
            taus = np.array([r["tau_alpha"] for r in ok])
            s.update(z=zm, z_err=err, z_sigma_bmcsl=(zm - s["bmcsl"]) / err,
                     tau_alpha=float(np.exp(np.log(taus).mean())),
                     tau_min=float(taus.min()), tau_max=float(taus.max()),
                     sweeps_mean=float(np.mean([r["sweeps"] for r in ok])),
                     wall_mean=float(np.mean([r["wall"] for r in ok])))
        out.append(s)
    return out


def chart(summary, rows, diameters, path):
    """tau_alpha(phi) and Z(phi) relative to BMCSL, in %, per chain (passed: filled, with the
    settled window's error; refused: open, the mean and scatter of its chunks), by start."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def rel(z, ref):
        return 100.0 * (np.asarray(z, float) / ref - 1.0)

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    colour = {"grown": "C0", "ladder": "C2", "from_above": "C3", "continued_below": "C1", "continued_above": "C4"}
    shift = {"grown": -0.0008, "ladder": 0.0, "from_above": 0.0008, "continued_below": -0.0004,
             "continued_above": 0.0012}
    for r in rows:
        start = r.get("start", "grown")
        c, x = colour.get(start, "C0"), r["phi"] + shift.get(start, 0.0)
        if r["passed"]:
            a.plot(r["phi"], r["tau_alpha"], "o", color=c, alpha=0.6)
            b.errorbar(x, rel(r["z"], r["bmcsl"]), 100 * r["z_err"] / r["bmcsl"], fmt="o", color=c, alpha=0.7,
                       capsize=2)
        elif r.get("chunks"):
            zs = rel([ch["z"] for ch in r["chunks"]], r["bmcsl"])
            b.errorbar(x, np.nanmean(zs), np.nanstd(zs), fmt="o", mfc="none", color=c, alpha=0.8, capsize=2)
    for start, c in colour.items():
        a.plot([], [], "o", color=c, label=f"{start} start")
        b.plot([], [], "o", color=c, label=f"{start}: passed (settled window)")
    b.plot([], [], "o", mfc="none", color="k", label="refused: its chunks' mean +- scatter")
    b.axhline(0.0, color="k", ls="--", lw=0.8)
    a.legend(fontsize=8)
    a.set_yscale("log")
    a.set_xlabel("phi")
    a.set_ylabel("tau_alpha (sweeps, after settling)")
    b.set_xlabel("phi")
    b.set_ylabel("(Z - BMCSL) / BMCSL  [%]")
    b.legend(fontsize=7)
    fig.suptitle(f"swap MC (window 0.2), settled-v2, N = {rows[0]['n']}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def estimate(args, rate):
    """Expected sweeps: first chunk + settling + the settled window (>= 3 chunks of 3 tau_alpha), with
    settling taken as 0 (lower bound) and as 10 tau_alpha (the grown state aging that long)."""
    print(f"expected cost at N = {args.n}, {rate:.3g} s per particle-sweep (one core), per chain:")
    total = [0.0, 0.0]
    for phi in args.phi:
        tau = _tau_guess(phi)
        lo, hi = (2 + 9) * tau, (2 + 10 + 9) * tau
        c = [lo * args.n * rate, hi * args.n * rate]
        total = [total[0] + c[0] * args.chains, total[1] + c[1] * args.chains]
        print(f"  phi {phi}: tau_alpha ~ {tau:.2g} sweeps: {lo:.2g}-{hi:.2g} sweeps, "
              f"{c[0] / 60:.0f}-{c[1] / 60:.0f} min")
    print(f"  all {len(args.phi)} phi x {args.chains} chains: {total[0] / 3600:.1f}-{total[1] / 3600:.1f} core-hours")


def merge(paths, out: Path) -> int:
    """Combine the chains of several result files into one (summary and chart made anew)."""
    from granshear.swapmc.grow import grow

    rows, parts = [], []
    for p in paths:
        d = json.loads(Path(p).read_text())
        rows += d["chains"]
        parts.append(dict(file=str(p), wall=d.get("wall"), chains=len(d["chains"])))
    if not rows:
        raise SystemExit("error: --merge: the files hold no chains")
    n = rows[0]["n"]
    summary = summarise(rows)
    res = dict(what="swap MC tau_alpha(phi) and Z(phi) under the settled-v2 rule (merged)", n=n, d=3,
               chains=rows, summary=summary, two_sided=two_sided(rows), merged_from=parts, tau_guess=TAU_GUESS)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(finite_json(res), indent=1))
    chart(summary, rows, grow(n, 3, 0.5, seed=0).diameters, out.with_suffix(".png"))
    md = markdown(rows) + "".join(
        f"\nφ = {t['phi']}: Z from below {t['z_below']:.2f} ± {t['z_below_err']:.2f} ({t['chains_below']} chains), "
        f"from above {t['z_above']:.2f} ± {t['z_above_err']:.2f} ({t['chains_above']}): {t['sigma']:+.1f}σ "
        "(every passed row's settled window; a continued chain appears once per segment: the bracket that counts, "
        "one window per trajectory, is benchmarks/bracket_swapmc.py's, results/swapmc_bracket.md)\n"
        for t in res["two_sided"])
    out.with_suffix(".md").write_text(md)
    print(md)
    return 0


def two_sided(rows) -> list:
    """Per phi with passed chains started from below (grown, ladder, continued from below) and
    from above (expanded, continued from above): `granshear.swapmc.bracket.bracket` of their
    settled windows (chunk-scatter errors): each side's Z, their difference in combined errors,
    and whether the bracket closed (the bracketed equilibrium Z and its error)."""
    from granshear.swapmc.bracket import ChainWindow, bracket

    sides = {"grown": "below", "ladder": "below", "continued_below": "below", "from_above": "above",
             "continued_above": "above"}
    out = []
    for phi in sorted({r["phi"] for r in rows}):
        ws = [ChainWindow.from_chunks(r["chunks"], sides[r.get("start", "grown")],
                                      f"{r.get('start', 'grown')} s{r['seed']}", first=int(r["settled_chunk"]))
              for r in rows if r["phi"] == phi and r["passed"] and r.get("settled_chunk") is not None]
        if {w.side for w in ws} == {"below", "above"}:
            b = bracket(ws)
            out.append(dict(phi=phi, z_below=b.z_below, z_below_err=b.z_below_err, chains_below=b.chains_below,
                            z_above=b.z_above, z_above_err=b.z_above_err, chains_above=b.chains_above,
                            sigma=b.sigma, closed=b.passed, z=b.z if b.passed else None,
                            z_err=b.z_err if b.passed else None, message=b.message, windows=b.scalars()["windows"]))
    return out


def markdown(rows) -> str:
    """One table row per chain: phi, start, verdict, settling, tau_alpha, Z +- error against
    BMCSL, sweeps, wall, bond order."""
    head = ("| φ | start | passed | settled at (sweeps) | τα (sweeps) | Z (settled window) | BMCSL | sweeps | "
            "wall (s) | solid fraction |\n|---|---|---|---|---|---|---|---|---|---|\n")
    out = []
    for r in sorted(rows, key=lambda r: (r["phi"], r.get("start", "grown"), r["seed"])):
        z = (f"{r['z']:.2f} ± {r['z_err']:.2f} ({r['z_sigma_bmcsl']:+.1f}σ)" if r.get("z") is not None else "—")
        last = r["chunks"][-1] if r.get("chunks") else {}
        if r.get("z") is None and last:  # (refused: the chunks' Z, their range and mean, the last one)
            zs = np.array([c["z"] for c in r["chunks"]], float)
            z = (f"chunks {np.nanmin(zs):.2f}–{np.nanmax(zs):.2f}, mean {np.nanmean(zs):.2f}; last "
                 f"{last['z']:.2f} ± {last['z_err']:.2f}")
        sf = r.get("solid_fraction")
        out.append(f"| {r['phi']} | {r.get('start', 'grown')} (seed {r['seed']}) | {'yes' if r['passed'] else 'no'} | "
                   f"{r.get('settled_sweep', '—')} | {r.get('tau_alpha', float('nan')):.3g} | {z} | {r['bmcsl']:.2f} | "
                   f"{r['sweeps']:.3g} | {r['wall']:.0f} | {'—' if sf is None else f'{sf:.3f}'} |")
    return head + "\n".join(out) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--phi", type=float, nargs="+", default=PHI)
    ap.add_argument("--chains", type=int, default=2, help="chains (seeds 0..chains-1) per phi")
    ap.add_argument("--seeds", type=int, nargs="+", default=None, help="chain seeds (overrides --chains)")
    ap.add_argument("--ladder", default=None, metavar="FROM",
                    help="compression ladder from the swap-MC chains stored in FROM (a path with {seed})")
    ap.add_argument("--ladder-run", default="swapmc", help="the chain's run name in FROM (default swapmc)")
    ap.add_argument("--from-above", default=None, metavar="FROM",
                    help="the two-sided test: one chain per --phi and seed from the final state of the chain stored "
                         "in FROM (a path with {seed}; run --ladder-run) at a HIGHER phi, expanded to phi "
                         "(rows start = from_above, stores <work>/above_phi<phi>_s<seed>.h5)")
    ap.add_argument("--continue", dest="cont", default=None, metavar="FROM",
                    help="continue a stored chain at the same phi: a new chain (its own store <work>/cont_<side>_phi<phi>_"
                         "s<seed>.h5, delta tuned anew for --first / 5 sweeps) from the final state of the chain in FROM "
                         "(a path with {seed}; run --ladder-run), e.g. to see whether a passed chain's Z keeps drifting")
    ap.add_argument("--side", choices=("below", "above"), default=None,
                    help="with --continue: the side from which the continued chain approached phi (rows continued_<side>)")
    ap.add_argument("--first", type=int, nargs="+", default=None,
                    help="first chunk (= tuning) sweeps per phi (default 2 x the tau_alpha table, min 2000)")
    ap.add_argument("--min-tau", type=float, default=3.0)
    ap.add_argument("--max-tau", type=float, default=40.0, help="max_sweeps in tau_alpha of the table")
    ap.add_argument("--max-sweeps", type=int, default=None, help="max_sweeps (overrides --max-tau)")
    ap.add_argument("--window", type=float, default=0.2, help="swap window")
    ap.add_argument("--out", default=str(HERE / "results" / "swapmc_deep"))
    ap.add_argument("--work", default="runs/bench_swapmc_deep")
    ap.add_argument("--merge", nargs="+", default=None, metavar="JSON",
                    help="run nothing: combine the chains of these result files (e.g. the grown and the ladder runs, "
                         "separate processes) into --out (.json, .png)")
    ap.add_argument("--estimate-only", action="store_true")
    ap.add_argument("--rate", type=float, default=None, help="s per particle-sweep for --estimate-only")
    args = ap.parse_args(argv)
    out = Path(args.out)
    if args.estimate_only:
        rate = args.rate
        if rate is None:
            if not out.with_suffix(".json").exists():
                ap.error(f"--estimate-only needs --rate (s per particle-sweep) or a measured "
                         f"{out.with_suffix('.json')} from an earlier run")
            rows = json.loads(out.with_suffix(".json").read_text())["chains"]
            rate = float(np.median([r["s_per_particle_sweep"] for r in rows]))
        if not (math.isfinite(rate) and rate > 0):
            ap.error(f"--rate must be a finite number > 0 (s per particle-sweep), got {rate}")
        estimate(args, rate)
        return 0
    if args.merge:
        return merge(args.merge, out)
    firsts = args.first or [max(2000, _round(2 * _tau_guess(p))) for p in args.phi]
    if len(firsts) != len(args.phi):
        ap.error("--first needs one value per --phi")
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    seeds = args.seeds if args.seeds is not None else list(range(args.chains))
    if args.cont or args.from_above:  # (one chain per seed and phi from a stored chain's final state)
        from granshear.swapmc import compress

        if args.cont and args.side is None:
            ap.error("--continue needs --side below|above (how the continued chain approached phi)")
        opt = "--continue" if args.cont else "--from-above"
        made = []
        for seed in seeds:
            src, source = ladder_source(args.cont or args.from_above, seed, args.ladder_run)
            for phi, first in zip(args.phi, firsts):
                if args.cont and abs(src.phi - phi) > 1e-9:
                    ap.error(f"{opt}: the stored state is at phi = {src.phi:.6f}, not {phi}")
                if args.from_above and not src.phi > phi:
                    ap.error(f"{opt}: the stored state is at phi = {src.phi:.4f}, not above {phi}")
                start = src if args.cont else compress(src, phi, seed=seed)
                made.append(run_chain(args, phi, seed, first, work, start=start, source=source,
                                      kind=f"continued_{args.side}" if args.cont else "from_above"))
        rows = [m[0] for m in made]
    elif args.ladder:
        if "{seed}" not in args.ladder:
            ap.error("--ladder needs a path template with {seed}")
        made = [run_ladder(args, seed, firsts, work) for seed in seeds]
        rows = [r for m in made for r in m[0]]
    else:
        made = [run_chain(args, phi, seed, first, work) for phi, first in zip(args.phi, firsts) for seed in seeds]
        rows = [m[0] for m in made]
    summary = summarise(rows)
    res = dict(what="swap MC tau_alpha(phi) and Z(phi) under the settled-v2 rule", n=args.n, d=3,
               swap_window=args.window, min_tau=args.min_tau, chains=rows, summary=summary,
               wall=time.perf_counter() - t0, tau_guess=TAU_GUESS)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(finite_json(res), indent=1))
    chart(summary, rows, made[0][1].diameters, out.with_suffix(".png"))
    for s in summary:
        z = f"Z = {s['z']:.3f} +- {s['z_err']:.3f} (BMCSL {s['bmcsl']:.3f}, {s['z_sigma_bmcsl']:+.1f} sigma), " \
            f"tau_alpha {s['tau_alpha']:.3g} ({s['tau_min']:.3g}-{s['tau_max']:.3g})" if s["passed"] else "none passed"
        print(f"phi {s['phi']} ({s['start']}): {s['passed']}/{s['chains']} passed; {z}")
    rate = float(np.median([r["s_per_particle_sweep"] for r in rows]))
    print(f"measured {rate:.3g} s per particle-sweep (median over chains, wall time of the chunks, at N = "
          f"{args.n}; the cost per move depends on N and phi); at N = 1000:")
    estimate(argparse.Namespace(n=1000, phi=PHI, chains=2), rate)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
