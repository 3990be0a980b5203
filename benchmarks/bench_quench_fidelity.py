"""Benchmark: the quench's compression step to P0 = 10 (``dphi_p``), cost against what the
Fig. 3 observables see.

Why: the paper compresses a jammed packing to P0 in steps dphi_p = 1e-5 (Methods, "Simulation
protocol of compression quench"); the `local` and `central` presets of fig3_yielding use 1e-4.
At P0 = 10 that compression is most of a sample's cost (the central run: quench 16-24 min of a
~25-min P0 = 10 sample at N = 1000, `granshear status`' cost line), and 1e-5 would cost ~10x.
Near jamming (P0 = 1e-2) the compression is one to a few steps and dphi_p does not matter.

Set-up: the AQS fidelity atlas' states (`bench_aqs_fidelity.py`: N = 128, phi_g = 0.62, 0.64 x
6 seeds, swap MC 3e5 sweeps; made here with its own code if missing). Every variant starts from
the same jammed packing (the atlas' quench to P0 = 1e-2, its ``jammed`` snapshot at phi_j), runs
the paper's quench from it to P0 = 10 (the jamming search from phi_j is the same for every
variant: only dphi_p differs) and then the same AQS shear (the central run's P0 = 10 settings,
d_eps = 2e-3, to eps = 0.2). The reference is the paper's dphi_p = 1e-5.

Measured per variant: the compression's minimisations and wall time per state; where each
state's curve parts from the reference's (`aqs_fidelity_metrics.divergence_strain`, 1e-3 of the
largest stress); the states at P0
(phi_0, Z, the shear modulus of the first step, (sigma(2e-3) - sigma(0)) / 2e-3) paired against the reference's;
the averaged curve's distance from the reference's in standard errors
(`aqs_fidelity_metrics.curve_distance_over_sem`); nu, eps_peak, sigma_peak, eps_b with bootstrap
errors over the states (`granshear.analysis.GroupAnalysis`, as the atlas). Writes
benchmarks/results/quench_fidelity.json and .png (cost against error).

    python benchmarks/bench_quench_fidelity.py run          # resumable; ~1 core-hour here
    python benchmarks/bench_quench_fidelity.py analyse
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import aqs_fidelity_metrics as M  # noqa: E402
import bench_aqs_fidelity as B  # noqa: E402

OUT = HERE / "results" / "quench_fidelity"
DPHI_P = (1e-5, 3e-5, 1e-4, 3e-4, 1e-3)   #: the first is the reference (the paper's)
P0 = 10.0
STEP, MAX_STRAIN = 2e-3, 0.2              #: the central run's AQS at P0 = 10 (atlas-certified)


def variant_key(phi_g, seed, dphi_p) -> str:
    return f"phig{phi_g:g}_s{seed}_dphip{dphi_p:g}"


def variant_task(t: dict, path) -> dict:
    """Quench the state's jammed packing to P0 with ``dphi_p``, then shear it; resumable (the
    quench is stored when it ends, the shear resumes from its checkpoints)."""
    from granshear.quench import quench, store_quench
    from granshear.shear import aqs
    from granshear.store import Store

    st = Store(path)
    if not (st.has_run("quench") and st.run_attrs("quench").get("complete")):
        src = Store(t["state"], create=False)
        pj = src.read_run_packing("quench_P0.01", "jammed")
        q = quench(pj, t["p0"], dphi0=t["dphi0"], dphi_min=t["dphi_min"], dphi_p=t["dphi_p"], tol=t["tol"])
        store_quench(st, "quench", pj, q, overwrite=True)
    start = st.read_run_packing("quench", "p0")
    res = aqs(start, t["max_strain"], t["step"], store=st, run="shear", tol=t["tol"])
    return dict(key=t["key"], wall_time=res.wall_time, quench=st.run_attrs("quench")["result"])


def run(args):
    from granshear.ensemble import run_ensemble

    states = [dict(B.DEFAULTS, key=f"phig{pg:g}_s{s}", phi_g=pg, seed=s, p0=[1e-2],
                   path=str(B.state_path(args.states, pg, s))) for pg in args.phi_g for s in range(args.samples)]
    missing = [t for t in states if not Path(t["path"]).is_file()]
    if missing:  # (the atlas' own states: swap MC and the quench to P0 = 1e-2, with its settings)
        Path(args.states, "states").mkdir(parents=True, exist_ok=True)
        for t in missing:
            B.state_task(t)
    tasks = [dict(key=variant_key(t["phi_g"], t["seed"], dp), state=t["path"], phi_g=t["phi_g"], seed=t["seed"],
                  dphi_p=dp, p0=P0, dphi0=B.DEFAULTS["dphi0"], dphi_min=B.DEFAULTS["dphi_min"],
                  tol=B.DEFAULTS["tol_quench"], step=STEP, max_strain=MAX_STRAIN)
             for dp in args.dphi_p for t in states]   # (cheapest first: the coarse variants come out early)
    tasks.sort(key=lambda t: -t["dphi_p"])
    run_ensemble(variant_task, tasks, args.out, serial=args.workers == 0, n_workers=args.workers or None,
                 run_name="shear")
    return 0


def _load(out: Path, phi_g, seed, dphi_p):
    from granshear.store import Store

    p = out / f"{variant_key(phi_g, seed, dphi_p)}.h5"
    if not p.is_file():
        return None
    st = Store(p, create=False)
    if not (st.has_run("shear") and st.run_attrs("shear").get("complete")):
        return None
    q = st.run_attrs("quench")["result"]
    lg = st.read_log("quench")
    phase = np.asarray(lg["phase"]).astype(str)
    comp = np.isin(phase, ["compress", "refine"])
    sh = st.read_log("shear")
    x, y = np.asarray(sh["strain"], float), np.asarray(sh["stress"], float)
    return dict(phi0=q["phi0"], pressure=q["pressure"], z=q["z"], z_nonrattler=q["z_nonrattler"],
                quench_wall=q["wall_time"], compress_minimizations=int(comp.sum()),
                compress_iterations=int(np.asarray(lg["iterations"])[comp].sum()),
                # (the quench's wall split by iterations: the log holds no per-minimisation time)
                compress_wall=q["wall_time"] * np.asarray(lg["iterations"])[comp].sum() / max(q["iterations"], 1),
                g0=float((y[1] - y[0]) / (x[1] - x[0])), strain=x, stress=y, aqs_wall=float(np.sum(sh["wall_time"][1:])))


def _observables(curves):
    from granshear.analysis import GroupAnalysis

    g = GroupAnalysis(eps_min=1e-2, x=0.9, c=0.98, yield_fallback="raw_max").compute(curves)
    d = g.as_dict()
    return {k: float(d[k]) if d[k] is not None else math.nan
            for k in ("nu", "nu_err", "eps_Y", "eps_Y_err", "sigma_Y", "sigma_Y_err", "eps_b", "eps_b_err")}, \
        d["yield_method"]


def analyse(args):
    out = Path(args.out)
    rows, curves_all = [], {}
    for pg in args.phi_g:
        data = {dp: [_load(out, pg, s, dp) for s in range(args.samples)] for dp in args.dphi_p}
        ref_dp = args.dphi_p[0]
        for dp in args.dphi_p:
            both = [(r, v) for r, v in zip(data[ref_dp], data[dp]) if r is not None and v is not None]
            if len(both) < 3:
                print(f"phi_g = {pg:g}, dphi_p = {dp:g}: {len(both)} states finished with the reference (3 needed)")
                continue
            ref = [r for r, _ in both]
            var = [v for _, v in both]
            rc = [(r["strain"], r["stress"]) for r in ref]
            vc = [(v["strain"], v["stress"]) for v in var]
            curves_all[(pg, dp)] = vc
            dist = M.curve_distance_over_sem(rc, vc, rc[0][0])
            obs_r, meth_r = _observables(rc)
            obs_v, meth_v = _observables(vc)
            row = dict(phi_g=pg, dphi_p=dp, states=len(both),
                       compress_minimizations=float(np.mean([v["compress_minimizations"] for v in var])),
                       compress_wall=float(np.mean([v["compress_wall"] for v in var])),
                       compress_wall_ratio=float(np.sum([v["compress_wall"] for v in var]) /
                                                 np.sum([r["compress_wall"] for r in ref])),
                       quench_wall=float(np.mean([v["quench_wall"] for v in var])),
                       curve_distance=dist["total"], curve_rel_diff=dist["rel_diff"],
                       # (per state: the first strain where the two curves differ by > 1e-3 of the
                       # reference's largest stress, i.e. where the two protocols' paths part)
                       diverge_eps=[M.divergence_strain((r["strain"], r["stress"]), (v["strain"], v["stress"]), 1e-3)
                                    for r, v in both],
                       yield_method=meth_v, yield_method_ref=meth_r)
            for k in ("phi0", "z", "g0", "pressure"):   # paired: the same state, two protocols
                d = np.array([v[k] - r[k] for r, v in both])
                spread = np.std([r[k] for r in ref], ddof=1)
                row[f"{k}_diff"] = float(np.mean(d))
                row[f"{k}_diff_sem"] = float(np.std(d, ddof=1) / np.sqrt(d.size)) if dp != ref_dp else 0.0
                row[f"{k}_diff_over_spread"] = float(np.mean(d) / spread) if spread > 0 else math.nan
            for k in ("nu", "eps_Y", "sigma_Y", "eps_b"):
                row[k], row[f"{k}_err"] = obs_v[k], obs_v[f"{k}_err"]
                row[f"{k}_ref"], row[f"{k}_ref_err"] = obs_r[k], obs_r[f"{k}_err"]
                row[f"{k}_z"] = M.difference_z(obs_v[k], obs_r[k], obs_r[f"{k}_err"], obs_v[f"{k}_err"])
            rows.append(row)
            print(f"phi_g = {pg:g}, dphi_p = {dp:g} ({len(both)} states): compression "
                  f"{row['compress_minimizations']:.0f} minimisations, {row['compress_wall']:.1f} s "
                  f"({row['compress_wall_ratio']:.3f} of the reference's); phi0 {row['phi0_diff']:+.2e}, Z "
                  f"{row['z_diff']:+.3f}, G0 {row['g0_diff']:+.3g} ({row['g0_diff_over_spread']:+.2f} of the spread); "
                  f"curve D = {row['curve_distance']:.2f} SE, paths part at eps = "
                  f"{', '.join('never' if not math.isfinite(e) else f'{e:g}' for e in row['diverge_eps'])}; nu {row['nu']:.3f} vs {row['nu_ref']:.3f} "
                  f"(z {row['nu_z']:+.2f}), eps_peak z {row['eps_Y_z']:+.2f}, sigma_peak z {row['sigma_Y_z']:+.2f}, "
                  f"eps_b z {row['eps_b_z']:+.2f}")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(dict(description=__doc__.split("\n")[0], p0=P0, step=STEP,
                                               max_strain=MAX_STRAIN, reference_dphi_p=args.dphi_p[0], rows=rows,
                                               time=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())), indent=1))
    print(f"wrote {args.json}")
    if rows:
        plot(rows, curves_all, Path(args.json).with_suffix(".png"))
    return 0


def plot(rows, curves_all, path: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    marks = {"curve_distance": ("curve D (SE)", "o"), "nu_z": ("|z| nu", "s"), "eps_Y_z": ("|z| eps_peak", "^"),
             "sigma_Y_z": ("|z| sigma_peak", "v"), "g0_diff_over_spread": ("|dG0| / spread", "D")}
    for i, pg in enumerate(sorted({r["phi_g"] for r in rows})):
        rs = sorted([r for r in rows if r["phi_g"] == pg and r["dphi_p"] != min(x["dphi_p"] for x in rows)],
                    key=lambda r: r["dphi_p"])
        for k, (label, m) in marks.items():
            ax[0].plot([r["compress_wall_ratio"] for r in rs], [abs(r[k]) for r in rs], m + ("-" if i == 0 else "--"),
                       label=f"{label}, phi_g {pg:g}", alpha=0.8)
            for r in rs:
                ax[0].annotate(f"{r['dphi_p']:g}", (r["compress_wall_ratio"], abs(r[k])), fontsize=6)
    ax[0].axhline(1.0, color="k", lw=0.8, ls=":")
    ax[0].set_xscale("log")
    ax[0].set_xlabel("compression wall time / the paper's dphi_p = 1e-5")
    ax[0].set_ylabel("error in standard errors")
    ax[0].set_title(f"P0 = {P0:g}: cost against error (labels: dphi_p)")
    ax[0].legend(fontsize=6, ncol=2)
    for (pg, dp), cs in sorted(curves_all.items()):
        if pg != max(p for p, _ in curves_all):
            continue
        x = cs[0][0]
        Y = M.ensemble_on_grid(cs, x)
        ax[1].plot(x, np.nanmean(Y, axis=0), label=f"dphi_p {dp:g}")
    ax[1].set_xlabel("strain")
    ax[1].set_ylabel("mean stress")
    ax[1].set_title(f"average curves, phi_g = {max(p for p, _ in curves_all):g}")
    ax[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    for name in ("run", "analyse"):
        p = sub.add_parser(name)
        p.add_argument("--out", default=str(OUT), help="variant stores (gitignored)")
        p.add_argument("--states", default=str(B.OUT), help="the atlas' folder holding states/ (made if missing)")
        p.add_argument("--phi-g", type=float, nargs="+", default=B.DEFAULTS["phi_g"])
        p.add_argument("--samples", type=int, default=B.DEFAULTS["samples"])
        p.add_argument("--dphi-p", type=float, nargs="+", default=list(DPHI_P),
                       help="compression steps; the first is the reference")
        if name == "run":
            p.add_argument("--workers", type=int, default=1, help="Dask LocalCluster workers (0: in this process)")
        else:
            p.add_argument("--json", default=str(HERE / "results" / "quench_fidelity.json"))
    args = ap.parse_args(argv)
    for dp in args.dphi_p:
        if not (dp > 0 and math.isfinite(dp)):
            raise SystemExit(f"error: --dphi-p must be finite numbers > 0, got {dp}")
    return run(args) if args.cmd == "run" else analyse(args)


if __name__ == "__main__":
    sys.exit(main())
