"""Measured costs of the pipeline's stages, read back from the stores of runs made here: what
`granshear.pipeline.estimate_sample_seconds` is fitted to (its NOTE cites this file's output).

For every sample store under the run folders given (``samples/*.h5``, the layout of the
workflow scenes) and every swap-MC preparation (``prep/*.h5``):
  swap MC  : seconds per sweep (tuning included) and sweeps run against the first chunk's
             ``sweeps`` (a min_tau chain tops it up), per phi_g;
  quench   : minimisations and seconds per minimisation;
  AQS      : seconds per step over the finished samples' whole curves (what the cost model is
             fitted to), and over all samples split into jammed (P > 1e-8) and unjammed steps,
             and FIRE iterations per step, per (N, P0, step).
Wall times are per row as stored (the machine's load included: 2 workers on 2 cores here).

    python benchmarks/measured_costs.py runs/fig3_central [more run folders]
writes benchmarks/results/measured_costs.json and prints one line per group.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from granshear.analysis.curves import P_UNJAM
from granshear.store import Store

ROOT = Path(__file__).resolve().parent
UNJAMMED_P = P_UNJAM  # (granshear.analysis.curves: P < 1e-8)


def _swapmc(st: Store):
    if "swapmc" not in st.runs() or not st.run_attrs("swapmc").get("complete"):
        return None
    a = st.run_attrs("swapmc")
    r = a["result"]
    if a.get("kind") == "swapmc_chain":
        chunks = [st.run_attrs(c)["result"] for c in r["chunks"]]
        sweeps = sum(c["sweeps"] + c["tune_sweeps"] for c in chunks)
        wall = sum(c["wall_time"] for c in chunks)
        first = a["params"]["first_sweeps"]
    else:
        sweeps, wall, first = r["sweeps"] + r["tune_sweeps"], r["wall_time"], r["sweeps"]
    return dict(sweeps=int(sweeps), first_sweeps=int(first), wall=float(wall), n_tau=r.get("n_tau"))


def sample_costs(path: Path) -> dict:
    st = Store(path, create=False)
    runs = st.runs()
    t = st.run_attrs("sample")["params"] if "sample" in runs else {}
    row = dict(store=str(path), n=t.get("n"), p0=t.get("p0"), phi_g=t.get("phi_g"), step=t.get("step"),
               finished=bool("sample" in runs and st.run_attrs("sample").get("complete")))
    if "quench" in runs and st.run_attrs("quench").get("complete"):
        q = st.run_attrs("quench")["result"]
        row.update(quench_minimizations=q["n_minimizations"], quench_wall=q["wall_time"],
                   quench_seconds_per_minimization=q["wall_time"] / max(q["n_minimizations"], 1))
    if "shear" in runs:
        lg = st.read_log("shear")
        if len(lg.get("strain", [])) > 1:
            w, p, it = lg["wall_time"][1:], lg["pressure"][1:], lg["iterations"][1:]
            jam = p > UNJAMMED_P
            row.update(aqs_steps=int(len(w)), aqs_strain=float(lg["strain"][-1]), aqs_wall=float(w.sum()),
                       aqs_seconds_per_step=float(w.mean()),
                       aqs_seconds_per_step_jammed=float(w[jam].mean()) if jam.any() else None,
                       aqs_seconds_per_step_unjammed=float(w[~jam].mean()) if (~jam).any() else None,
                       aqs_unjammed_fraction=float((~jam).mean()), aqs_iterations_per_step=float(it.mean()),
                       aqs_seconds_per_iteration=float(w.sum() / max(it.sum(), 1)))
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folders", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "measured_costs.json")
    args = ap.parse_args(argv)
    samples, preps = [], []
    for folder in args.folders:
        for path in sorted((folder / "samples").glob("*.h5")):
            samples.append(sample_costs(path))
        for path in sorted((folder / "prep").glob("*.h5")):
            st = Store(path, create=False)
            s = _swapmc(st)
            if s is not None:
                t = st.run_attrs("sample")["params"] if "sample" in st.runs() else {}
                preps.append(dict(store=str(path), n=t.get("n"), phi_g=t.get("phi_g"), **s,
                                  seconds_per_sweep=s["wall"] / s["sweeps"], sweeps_over_first=s["sweeps"] / s["first_sweeps"]))
    groups = {}
    for r in samples:
        groups.setdefault((r["n"], r["p0"], r["step"]), []).append(r)
    summary = []
    for (n, p0, step), rs in sorted(groups.items(), key=lambda kv: tuple(map(float, kv[0]))):
        def col(k):
            v = np.array([r[k] for r in rs if r.get(k) is not None], float)
            return (float(np.mean(v)), float(np.min(v)), float(np.max(v)), int(len(v))) if len(v) else None
        g = dict(n=n, p0=p0, step=step, samples=len(rs), finished=sum(r["finished"] for r in rs))
        # NOTE: what a cost model needs is the cost of a whole curve: samples under way are biased
        # to the steps right after unjamming (the dearest: the first model's 3x overestimate near
        # jamming came from them), so the finished samples' figures are given apart
        done = [r for r in rs if r["finished"] and r.get("aqs_steps")]
        g["aqs_seconds_per_step_finished"] = (
            (float(sum(r["aqs_wall"] for r in done) / sum(r["aqs_steps"] for r in done)),
             float(min(r["aqs_seconds_per_step"] for r in done)), float(max(r["aqs_seconds_per_step"] for r in done)),
             len(done)) if done else None)
        for k in ("quench_minimizations", "quench_seconds_per_minimization", "aqs_seconds_per_step",
                  "aqs_seconds_per_step_jammed", "aqs_seconds_per_step_unjammed", "aqs_unjammed_fraction",
                  "aqs_iterations_per_step", "aqs_seconds_per_iteration", "aqs_strain"):
            g[k] = col(k)
        summary.append(g)
        fmt = lambda c: "-" if c is None else f"{c[0]:.3g} [{c[1]:.3g}, {c[2]:.3g}] (n={c[3]})"  # noqa: E731
        print(f"N = {n}, P0 = {p0:g}, step = {step:g}: {len(rs)} samples ({g['finished']} finished); quench "
              f"{fmt(g['quench_minimizations'])} minimisations x {fmt(g['quench_seconds_per_minimization'])} s; "
              f"AQS, finished samples' whole curves {fmt(g['aqs_seconds_per_step_finished'])} s/step; all samples "
              f"{fmt(g['aqs_seconds_per_step'])} s/step (jammed {fmt(g['aqs_seconds_per_step_jammed'])}, "
              f"unjammed {fmt(g['aqs_seconds_per_step_unjammed'])}, unjammed fraction "
              f"{fmt(g['aqs_unjammed_fraction'])}), strain reached {fmt(g['aqs_strain'])}")
    for pg in sorted({p["phi_g"] for p in preps}):
        ps = [p for p in preps if p["phi_g"] == pg]
        print(f"swap MC phi_g = {pg:g}: {len(ps)} preps, {np.mean([p['seconds_per_sweep'] for p in ps]) * 1e3:.3g} "
              f"ms/sweep, sweeps run / first chunk {np.mean([p['sweeps_over_first'] for p in ps]):.2f}, n_tau "
              f"{min(p['n_tau'] for p in ps):.2f}-{max(p['n_tau'] for p in ps):.2f}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(dict(description=__doc__.split("\n")[0], groups=summary, samples=samples,
                                        preps=preps), indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
