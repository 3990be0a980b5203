"""Benchmark: minimizer="fire-plbfgs-unjammed" against the paper's FIRE, AQS side by side on the
same near-jamming states (issue #29, item 1).

Each state is sheared K steps twice, each method following its own chain (as a run would): the
paper's FIRE (``minimizer=None``) and the switch (plbfgs where the last minimum has E/N < 1e-13,
else FIRE, `granshear.minimizers.SwitchParams`). Per step: wall time (the minimisation; the step
with its measurement), iterations, the branch the switch took, the start state's E/N (read-only,
contact model: what the literal "state handed in" rule, ``unjammed_from="start"``, would see),
stress and pressure. Per state: the number of leading steps whose rows are identical bit for bit
(the switch must equal FIRE up to and including the step that unjams), max |delta sigma| and
|delta P| over all steps and over the jammed prefix, wall/iteration totals, and the cost on the
steps the switch gave to plbfgs against FIRE's on the same step indices of its own chain.

States: quenched here (the paper's protocol from a random 3D packing at phi = 0.62, P0 = 1e-2;
``--n``, ``--states``), or read from archived sample stores (``--from-stores GLOB``: each store is
copied to a temporary folder and opened read-only, the original is never touched; the packing is
run ``quench``'s ``p0`` (the AQS start, default) or run ``shear``'s ``final`` (``--label final``)).

Writes <out>.json, <out>.md, <out>.png (default benchmarks/results/minimizer_switch).

    python benchmarks/bench_minimizer_switch.py --n 256 --states 2 --steps 20            # ~5 min
    python benchmarks/bench_minimizer_switch.py --from-stores \\
        'docs/data/fig3_central/samples/P0.01_phig0.64_s*.h5' --states 4 --steps 40 --out /tmp/sw_n1000   # N = 1000: hours
"""
from __future__ import annotations

import argparse
import glob
import json
import math
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from granshear.provenance import finite_json

HERE = Path(__file__).resolve().parent
NAME = "fire-plbfgs-unjammed"
E_JAM = 1e-13


def make_states(args) -> list:
    """[(label, packing)]: quenched here, or read from copies of archived stores."""
    from granshear.packing import random_packing
    from granshear.quench import quench
    from granshear.store import Store

    out = []
    if args.from_stores:
        paths = sorted(glob.glob(args.from_stores))[:args.states]
        if not paths:
            raise SystemExit(f"--from-stores {args.from_stores!r}: no store matches")
        with tempfile.TemporaryDirectory(prefix="bench_switch_") as tmp:
            for src in paths:
                dst = Path(tmp) / Path(src).name
                shutil.copyfile(src, dst)          # (the archive itself is only read)
                st = Store(dst, create=False)
                run, lab = ("quench", "p0") if args.label == "p0" else ("shear", "final")
                pk = st.read_run_packing(run, lab)
                out.append((f"{Path(src).stem}:{run}/{lab}", pk))
                print(f"{out[-1][0]}: N = {pk.n}, strain {float(pk.info.get('strain', 0.0)):.4f}", flush=True)
        return out
    for seed in range(args.seed, args.seed + args.states):
        t0 = time.perf_counter()
        q = quench(random_packing(args.n, 3, 0.62, seed=seed), args.p0)
        out.append((f"n{args.n}_p{args.p0:g}_s{seed}", q.packing))
        print(f"state {out[-1][0]}: phi_j {q.phi_j:.5f} P {q.pressure:.3e} ({time.perf_counter() - t0:.0f} s quench)",
              flush=True)
    return out


def shear_chain(packing, steps: int, step: float, minimizer):
    """AQS ``steps`` steps with ``minimizer``; (log, per-step records of the minimisations)."""
    import granshear.shear.step as step_mod
    from granshear import shear
    from granshear.minimizers import _start_energy, switch_branch

    recs = []
    orig = step_mod.relax

    def relax(session, params, *a, **kw):
        e0 = _start_energy(session, 0.1)             # (reads positions and box only: FIRE's bits unchanged)
        r = orig(session, params, *a, **kw)
        recs.append(dict(start_energy=e0, branch=switch_branch(r) or "fire", stop_reason=r.stop_reason,
                         relax_wall=r.wall_time, iterations=r.iterations, evaluations=r.evaluations,
                         message=r.message[:300]))
        return r

    step_mod.relax = relax
    try:
        eps0 = float(packing.info.get("strain", 0.0))
        t0 = time.perf_counter()
        res = shear.aqs(packing, eps0 + steps * step, step, minimizer=minimizer)
        wall = time.perf_counter() - t0
    finally:
        step_mod.relax = orig
    return {k: np.asarray(v) for k, v in res.log.items()}, recs, wall


def compare(label, a, ra, wa, b, rb, wb) -> dict:
    """One state: FIRE's chain (a, ra) against the switch's (b, rb)."""
    cols = [c for c in a if c != "wall_time"]
    n = len(a["step"])
    same = 0
    for k in range(n):
        if all(np.array_equal(a[c][k], b[c][k], equal_nan=True) for c in cols):
            same += 1
        else:
            break
    br = [r["branch"] for r in rb]
    first_pl = next((k + 1 for k, x in enumerate(br) if x == "plbfgs"), None)
    pre = slice(0, first_pl if first_pl is not None else n)           # rows before the first plbfgs step
    ds, dp = np.abs(b["stress"] - a["stress"]), np.abs(b["pressure"] - a["pressure"])
    pl_idx = [k for k, x in enumerate(br) if x == "plbfgs"]
    row = dict(
        state=label, steps=n - 1, identical_leading_rows=same, first_plbfgs_step=first_pl,
        plbfgs_steps=len(pl_idx), plbfgs_own_finish=sum(rb[k]["stop_reason"] == "plbfgs" for k in pl_idx),
        start_rule_steps=sum(r["start_energy"] < E_JAM for r in rb),
        unjammed_rows_fire=int(np.sum(a["energy"][1:] < E_JAM)), unjammed_rows_switch=int(np.sum(b["energy"][1:] < E_JAM)),
        first_unjammed_step_fire=next((k for k in range(1, n) if a["energy"][k] < E_JAM), None),
        wall_fire=wa, wall_switch=wb, relax_wall_fire=sum(r["relax_wall"] for r in ra),
        relax_wall_switch=sum(r["relax_wall"] for r in rb),
        iterations_fire=int(sum(r["iterations"] for r in ra)), iterations_switch=int(sum(r["iterations"] for r in rb)),
        # the steps the switch gave to plbfgs, against FIRE's steps of the same index on its own chain
        pl_relax_wall_switch=sum(rb[k]["relax_wall"] for k in pl_idx),
        pl_relax_wall_fire=sum(ra[k]["relax_wall"] for k in pl_idx),
        pl_iterations_switch=int(sum(rb[k]["iterations"] for k in pl_idx)),
        pl_iterations_fire=int(sum(ra[k]["iterations"] for k in pl_idx)),
        max_dsigma=float(ds.max()), max_dP=float(dp.max()), max_dsigma_jammed_prefix=float(ds[pre].max()),
        max_dP_jammed_prefix=float(dp[pre].max()), sigma_scale=float(np.max(np.abs(a["stress"]))),
        P_scale=float(np.max(a["pressure"])),
        max_mean_force_switch=float(np.max(b["mean_force"][1:])), max_mean_force_fire=float(np.max(a["mean_force"][1:])),
        fire=dict(strain=a["strain"], stress=a["stress"], pressure=a["pressure"], energy=a["energy"],
                  iterations=a["iterations"], wall_time=a["wall_time"], steps=ra),
        switch=dict(strain=b["strain"], stress=b["stress"], pressure=b["pressure"], energy=b["energy"],
                    iterations=b["iterations"], wall_time=b["wall_time"], steps=rb),
    )
    after = slice(first_pl, None) if first_pl is not None else slice(n, None)
    row["rejammed_rows_fire"] = int(np.sum(a["energy"][after] >= E_JAM))     # back at E/N >= 1e-13
    row["rejammed_rows_switch"] = int(np.sum(b["energy"][after] >= E_JAM))
    ua, ub = a["energy"][after] < E_JAM, b["energy"][after] < E_JAM
    row["median_P_unjammed_fire"] = float(np.median(a["pressure"][after][ua])) if ua.any() else math.nan
    row["median_P_unjammed_switch"] = float(np.median(b["pressure"][after][ub])) if ub.any() else math.nan
    row["speedup_relax"] = row["relax_wall_fire"] / row["relax_wall_switch"] if row["relax_wall_switch"] > 0 else math.nan
    row["speedup_on_plbfgs_steps"] = (row["pl_relax_wall_fire"] / row["pl_relax_wall_switch"]
                                      if row["pl_relax_wall_switch"] > 0 else math.nan)
    return row


def chart(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(3, len(rows), figsize=(4.2 * len(rows), 9), squeeze=False, sharex="col")
    for j, r in enumerate(rows):
        a, b = r["fire"], r["switch"]
        ax = axs[0, j]
        ax.plot(a["strain"], a["stress"], "k.-", lw=1, label="paper's FIRE")
        ax.plot(b["strain"], b["stress"], "C1.--", lw=1, label=NAME)
        ax.set_title(r["state"], fontsize=8)
        ax.set_ylabel("sigma")
        ax.legend(fontsize=7)
        ax = axs[1, j]
        ax.semilogy(a["strain"], np.maximum(a["pressure"], 1e-16), "k.-", lw=1)
        ax.semilogy(b["strain"], np.maximum(b["pressure"], 1e-16), "C1.--", lw=1)
        ax.set_ylabel("P (floored at 1e-16)")
        ax = axs[2, j]
        ax.semilogy(a["strain"][1:], [s["relax_wall"] for s in a["steps"]], "k.-", lw=1, label="FIRE")
        pl = [s["branch"] == "plbfgs" for s in b["steps"]]
        w = np.array([s["relax_wall"] for s in b["steps"]])
        ax.semilogy(b["strain"][1:], w, "C1--", lw=1)
        ax.semilogy(b["strain"][1:][pl], w[pl], "C1o", ms=4, label="switch: plbfgs steps")
        ax.semilogy(b["strain"][1:][~np.array(pl)], w[~np.array(pl)], "C1x", ms=4, label="switch: FIRE steps")
        ax.set_ylabel("minimisation wall time per step [s]")
        ax.set_xlabel("strain")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def _nanmedian(xs) -> float:
    xs = [x for x in xs if math.isfinite(x)]
    return float(np.median(xs)) if xs else math.nan


def markdown(res) -> str:
    rows = res["rows"]
    lines = [
        f"# `minimizer=\"{NAME}\"` against the paper's FIRE: AQS side by side ({res['label']})",
        "",
        f"`benchmarks/bench_minimizer_switch.py {res['argv']}` on {res['host_note']}. {res['states_note']}",
        f"AQS steps of {res['step']:g}, {res['steps']} per state, each method on its own chain from the same start.",
        "Wall times: the minimisations only (`MinimizeResult.wall_time`), one process, the two chains one after the",
        "other on the shared 2-core machine (ratios are the figures to read). \"plbfgs steps\" = the steps the switch",
        "gave to plbfgs (the last minimum had E/N < 1e-13); their FIRE cost is FIRE's own chain's steps of the same",
        "index (after the chains part, another state; both unjammed there).",
        "",
        "| state | steps | identical leading rows | first plbfgs step | plbfgs steps (own finish) | start-rule steps "
        "| FIRE wall / iterations | switch wall / iterations | speed-up (all steps) | on the plbfgs steps: FIRE / "
        "switch wall (iterations) | max abs dsigma (jammed prefix) | max abs dP (jammed prefix) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['state']} | {r['steps']} | {r['identical_leading_rows']} | {r['first_plbfgs_step']} | "
            f"{r['plbfgs_steps']} ({r['plbfgs_own_finish']}) | {r['start_rule_steps']} | "
            f"{r['relax_wall_fire']:.2f} s / {r['iterations_fire']} | {r['relax_wall_switch']:.2f} s / "
            f"{r['iterations_switch']} | {r['speedup_relax']:.2f}x | {r['pl_relax_wall_fire']:.2f} / "
            f"{r['pl_relax_wall_switch']:.2f} s ({r['pl_iterations_fire']} / {r['pl_iterations_switch']}) | "
            f"{r['max_dsigma']:.2e} ({r['max_dsigma_jammed_prefix']:.1e}) | {r['max_dP']:.2e} "
            f"({r['max_dP_jammed_prefix']:.1e}) |")
    tot = res["totals"]
    rej = sum(r["rejammed_rows_fire"] + r["rejammed_rows_switch"] for r in rows)
    pf, ps = (_nanmedian([r[k] for r in rows]) for k in ("median_P_unjammed_fire", "median_P_unjammed_switch"))
    lines += [
        "",
        f"After the first plbfgs step, rows back at E/N >= 1e-13 (re-jammed): FIRE "
        f"{sum(r['rejammed_rows_fire'] for r in rows)}, switch {sum(r['rejammed_rows_switch'] for r in rows)}"
        + (" -- none: both chains stay unjammed to the end, where sigma ~ P ~ 0 for both, so the agreement of the "
           "curves after the chains part says nothing yet about where a sample re-jams (the atlas' question)."
           if rej == 0 else "."),
        f"Median P of the unjammed rows after that: FIRE {pf:.1e}, switch {ps:.1e} (plbfgs stops at a model mean "
        "force of tol/2 and usually far below it; FIRE just below tol: both meet the paper's criterion).",
    ]
    lines += [
        "",
        f"Totals: FIRE {tot['relax_wall_fire']:.2f} s, switch {tot['relax_wall_switch']:.2f} s of minimisation "
        f"({tot['speedup_relax']:.2f}x); {tot['plbfgs_steps']} of {tot['steps']} steps took the plbfgs branch; "
        f"the literal start-state rule (`unjammed_from=\"start\"`) would have taken {tot['start_rule_steps']}. "
        f"Largest mean residual force per particle of any step: FIRE {tot['max_mean_force_fire']:.1e}, switch "
        f"{tot['max_mean_force_switch']:.1e} (tol 1e-11, LAMMPS).",
        "",
        "Reading it:",
        "",
        "- *identical leading rows* counts rows 0..k equal in every column but wall time, bit for bit: it must reach",
        "  the first plbfgs step (the jammed steps and the unjamming step itself are the paper's FIRE); after it the",
        "  chains are different zero-energy states (unjammed minima are degenerate) and, once re-jammed, in general",
        "  different basins, so sigma and P differ there by up to the scale of the curves.",
        "- *start-rule steps*: the steps whose state handed in (after the affine step) has E/N < 1e-13. An AQS step of",
        "  1e-4 from an unjammed minimum closes the touching pairs' gaps by ~1e-5 D (E/N ~ 1e-7), so by that rule the",
        "  switch would almost never leave FIRE; the default decides by the last minimum (`unjammed_from`).",
        "",
        "## What this does not show (still to certify, issue #29)",
        "",
        "- This is a small run (N = 256 from quenches made here unless the label says otherwise). The certification",
        "  asked for: the switch in the fidelity atlas at N = 256 within eps = 0.25 at P0 = 1e-2 (averaged sigma and",
        "  P within the atlas' tolerance of the paper's protocol, `benchmarks/bench_aqs_fidelity.py`), and >= 1.5x",
        "  cheaper per near-jamming N = 1000 curve on >= 4 central-run states (`--from-stores",
        "  'docs/data/fig3_central/samples/P0.01_phig0.64_s*.h5' --states 4`, whole curves to eps = 0.25 at the",
        "  run's step 5e-4: hours per state). Neither was run here; `granshear.pipeline.AQS_MINIMIZER_FACTOR` keeps",
        "  1.0 (FIRE's cost) for the switch until then.",
        "- Whether the unjamming step itself (FIRE's, kept: its start is jammed) dominates the unjammed cost at",
        "  N = 1000: the switch cannot save on it.",
    ]
    return "\n".join(lines) + "\n"


def main(argv=None):
    import sys

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=256)
    ap.add_argument("--p0", type=float, default=1e-2)
    ap.add_argument("--states", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0, help="first seed of the states quenched here")
    ap.add_argument("--steps", type=int, default=20, help="AQS steps per state and method")
    ap.add_argument("--step", type=float, default=1e-4)
    ap.add_argument("--from-stores", default=None, metavar="GLOB")
    ap.add_argument("--label", choices=("p0", "final"), default="p0",
                    help="with --from-stores: the quench's P0 packing (the AQS start) or the shear's final one")
    ap.add_argument("--out", default=str(HERE / "results" / "minimizer_switch"))
    ap.add_argument("--note", default="", help="a label for the .md (e.g. the machine's load)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    states = make_states(args)
    rows = []
    for label, pk in states:
        a, ra, wa = shear_chain(pk, args.steps, args.step, None)
        b, rb, wb = shear_chain(pk, args.steps, args.step, NAME)
        rows.append(compare(label, a, ra, wa, b, rb, wb))
        r = rows[-1]
        print(f"{label}: identical rows {r['identical_leading_rows']}/{r['steps'] + 1}, plbfgs steps "
              f"{r['plbfgs_steps']} (first {r['first_plbfgs_step']}), start-rule steps {r['start_rule_steps']}; "
              f"minimisation wall FIRE {r['relax_wall_fire']:.2f} s, switch {r['relax_wall_switch']:.2f} s "
              f"({r['speedup_relax']:.2f}x); on plbfgs steps {r['pl_relax_wall_fire']:.2f} / "
              f"{r['pl_relax_wall_switch']:.2f} s; max |dsigma| {r['max_dsigma']:.2e} (jammed prefix "
              f"{r['max_dsigma_jammed_prefix']:.1e})", flush=True)
    keys = ("steps", "plbfgs_steps", "start_rule_steps", "relax_wall_fire", "relax_wall_switch", "iterations_fire",
            "iterations_switch", "pl_relax_wall_fire", "pl_relax_wall_switch")
    totals = {k: sum(r[k] for r in rows) for k in keys}
    totals["speedup_relax"] = totals["relax_wall_fire"] / totals["relax_wall_switch"]
    totals["max_mean_force_fire"] = max(r["max_mean_force_fire"] for r in rows)
    totals["max_mean_force_switch"] = max(r["max_mean_force_switch"] for r in rows)
    n = states[0][1].n
    res = dict(what=f"AQS with the paper's FIRE against minimizer={NAME!r}, side by side on the same states",
               label=args.note or f"N = {n}, {len(rows)} states, {args.steps} steps of {args.step:g}: a SMALL run",
               argv=" ".join(sys.argv[1:] if argv is None else argv), n=n, step=args.step, steps=args.steps,
               host_note="the shared 2-core machine (two long background jobs on both cores)",
               states_note=(f"States: {args.from_stores} ({args.label})." if args.from_stores else
                            f"States: {len(rows)} random 3D packings (phi = 0.62, seeds {args.seed}..) quenched "
                            f"with the paper's protocol to P0 = {args.p0:g} here."),
               rows=rows, totals=totals, wall=time.perf_counter() - t0)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(finite_json(res), indent=1))
    out.with_suffix(".md").write_text(markdown(res))
    chart(rows, out.with_suffix(".png"))
    print(f"totals: {totals}; {res['wall']:.0f} s; wrote {out}.json/.md/.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
