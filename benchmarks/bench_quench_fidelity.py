"""Benchmark: the quench's step sizes, cost against what the Fig. 3 observables see.

Two studies (``--study``), each against the paper's value on the same states:

``dphi_p`` -- the compression step from phi_j to P0 = 10. The paper compresses in steps of 1e-5
(Methods, "Simulation protocol of compression quench"); the `local` and `central` presets of
fig3_yielding use 1e-4. At P0 = 10 that compression is most of a sample's cost after the jamming
search (the central run: quench 16-24 min of a ~25-min P0 = 10 sample at N = 1000), and 1e-5
would cost ~10x. Near jamming (P0 = 1e-2) the compression is one to a few steps and dphi_p does
not matter. Every variant starts from the same jammed packing (the atlas' quench to P0 = 1e-2,
its ``jammed`` snapshot at phi_j): the jamming search from phi_j is the same for every variant,
only dphi_p differs. Reference 1e-5.

``dphi0`` -- the jamming search's initial step (the paper's 1e-4, halving to 1e-6 at every
jammed <-> unjammed flip): 475-697 minimisations in every central-run sample at both P0, about a
quarter of that run's cost. Every variant quenches the same swap-MC state to phi_j and P0 =
1e-2 and 10 (dphi_p = 1e-4, certified by the first study). Reference 1e-4.

Set-up: the AQS fidelity atlas' states (`bench_aqs_fidelity.py`: N = 128, phi_g = 0.62, 0.64 x
6 seeds, swap MC 3e5 sweeps; made here with its own code if missing). Each final state is
sheared as the central run shears it (FIRE, tol 1e-11, to eps = 0.2; d_eps = 2e-3 at P0 = 10 and
5e-4 near jamming, the atlas-certified steps).

Measured per variant: the quench's minimisations and wall time per state (the compression's or
the jamming search's share); phi_j; where each state's curve parts from the reference's
(`aqs_fidelity_metrics.divergence_strain`, 1e-3 of the largest stress); the states at P0 (phi_0,
Z, the shear modulus of the first step, (sigma(d_eps) - sigma(0)) / d_eps) paired against the
reference's; the averaged curve's distance from the reference's in standard errors
(`aqs_fidelity_metrics.curve_distance_over_sem`); nu, eps_peak, sigma_peak, eps_b with bootstrap
errors over the states (`granshear.analysis.GroupAnalysis`, as the atlas). Writes
benchmarks/results/quench_fidelity[_dphi0].json and .png (cost against error).

    python benchmarks/bench_quench_fidelity.py run [--study dphi0]      # resumable
    python benchmarks/bench_quench_fidelity.py analyse [--study dphi0]
(``dphi_p``: 34 min on 2 workers here beside the central run.)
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
P0 = 10.0
MAX_STRAIN = 0.2
#: the central run's AQS steps per P0 (atlas-certified: docs/aqs_fidelity.md)
STEPS = {1e-2: 5e-4, 10.0: 2e-3}
#: per study: the P0 it shears at, the values (the first is the reference, the paper's) and the
#: quench's start (the jammed packing at phi_j, or the swap-MC state)
STUDIES = {
    "dphi_p": dict(p0=(P0,), values=(1e-5, 3e-5, 1e-4, 3e-4, 1e-3), start="jammed"),
    "dphi0": dict(p0=(10.0, 1e-2), values=(1e-4, 3e-4, 1e-3), start="swapmc"),
}


def variant_key(phi_g, seed, value, study="dphi_p", p0=P0) -> str:
    if study == "dphi_p":   # (the first study's names, kept: its stores are reused)
        return f"phig{phi_g:g}_s{seed}_dphip{value:g}"
    return f"phig{phi_g:g}_s{seed}_P{p0:g}_{study}{value:g}"


def variant_task(t: dict, path) -> dict:
    """Quench the state's jammed packing (``start`` "jammed", the default) or its swap-MC state
    ("swapmc") to P0 with the task's dphi0, dphi_p, then shear it; resumable (the quench is stored
    when it ends, the shear resumes from its checkpoints)."""
    from granshear.quench import quench, store_quench
    from granshear.shear import aqs
    from granshear.store import Store

    st = Store(path)
    if not (st.has_run("quench") and st.run_attrs("quench").get("complete")):
        src = Store(t["state"], create=False)
        if t.get("start", "jammed") == "jammed":
            start = src.read_run_packing("quench_P0.01", "jammed")
        else:
            start = src.read_packing("swapmc")
        q = quench(start, t["p0"], dphi0=t["dphi0"], dphi_min=t["dphi_min"], dphi_p=t["dphi_p"], tol=t["tol"])
        store_quench(st, "quench", start, q, overwrite=True)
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
    study = STUDIES[args.study]
    tasks = []
    for v in args.values:
        for p0 in study["p0"]:
            for t in states:
                q = dict(dphi0=B.DEFAULTS["dphi0"], dphi_p=B.DEFAULTS["dphi_p"])
                q[args.study] = v
                task = dict(key=variant_key(t["phi_g"], t["seed"], v, args.study, p0), state=t["path"],
                            phi_g=t["phi_g"], seed=t["seed"], dphi_p=q["dphi_p"], p0=p0, dphi0=q["dphi0"],
                            dphi_min=B.DEFAULTS["dphi_min"], tol=B.DEFAULTS["tol_quench"], step=STEPS[p0],
                            max_strain=MAX_STRAIN)
                if study["start"] != "jammed":   # (the first study's tasks, as they were stored)
                    task["start"] = study["start"]
                tasks.append(task)
    # cheapest first: the coarse variants and P0 = 10 (coarse AQS steps) come out early
    tasks.sort(key=lambda t: (-t[args.study], -t["p0"]))
    run_ensemble(variant_task, tasks, args.out, serial=args.workers == 0, n_workers=args.workers or None,
                 run_name="shear")
    return 0


def _load(out: Path, phi_g, seed, value, study="dphi_p", p0=P0):
    from granshear.store import Store

    p = out / f"{variant_key(phi_g, seed, value, study, p0)}.h5"
    if not p.is_file():
        return None
    st = Store(p, create=False)
    if not (st.has_run("shear") and st.run_attrs("shear").get("complete")):
        return None
    q = st.run_attrs("quench")["result"]
    lg = st.read_log("quench")
    phase = np.asarray(lg["phase"]).astype(str)
    comp = np.isin(phase, ["compress", "refine"])
    jam = phase == "jam"
    its = np.asarray(lg["iterations"], float)
    sh = st.read_log("shear")
    x, y = np.asarray(sh["strain"], float), np.asarray(sh["stress"], float)
    return dict(phi0=q["phi0"], phi_j=q["phi_j"], pressure=q["pressure"], z=q["z"], z_nonrattler=q["z_nonrattler"],
                quench_wall=q["wall_time"], quench_minimizations=int(q["n_minimizations"]),
                compress_minimizations=int(comp.sum()), compress_iterations=int(its[comp].sum()),
                # (the quench's wall split by iterations: the log holds no per-minimisation time)
                compress_wall=q["wall_time"] * its[comp].sum() / max(q["iterations"], 1),
                jam_minimizations=int(jam.sum()), jam_wall=q["wall_time"] * its[jam].sum() / max(q["iterations"], 1),
                g0=float((y[1] - y[0]) / (x[1] - x[0])), strain=x, stress=y, aqs_wall=float(np.sum(sh["wall_time"][1:])))


def _observables(curves):
    from granshear.analysis import GroupAnalysis

    g = GroupAnalysis(eps_min=1e-2, x=0.9, c=0.98, yield_fallback="raw_max").compute(curves)
    d = g.as_dict()
    return {k: float(d[k]) if d[k] is not None else math.nan
            for k in ("nu", "nu_err", "eps_Y", "eps_Y_err", "sigma_Y", "sigma_Y_err", "eps_b", "eps_b_err")}, \
        d["yield_method"]


def _part(study: str) -> str:
    """The quench phase a study's step acts on (its cost is what the variants save)."""
    return "compress" if study == "dphi_p" else "jam"


def analyse(args):
    out = Path(args.out)
    study, vals = args.study, args.values
    part = _part(study)
    rows, curves_all = [], {}
    for p0 in STUDIES[study]["p0"]:
        for pg in args.phi_g:
            data = {v: [_load(out, pg, s, v, study, p0) for s in range(args.samples)] for v in vals}
            for v in vals:
                both = [(r, x) for r, x in zip(data[vals[0]], data[v]) if r is not None and x is not None]
                if len(both) < 3:
                    print(f"P0 = {p0:g}, phi_g = {pg:g}, {study} = {v:g}: {len(both)} states finished with the "
                          "reference (3 needed)")
                    continue
                rows.append(_compare(both, study, v, v == vals[0], p0, pg))
                curves_all[(p0, pg, v)] = [(x["strain"], x["stress"]) for _, x in both]
                r = rows[-1]
                print(f"P0 = {p0:g}, phi_g = {pg:g}, {study} = {v:g} ({r['states']} states): {part} "
                      f"{r[part + '_minimizations']:.0f} minimisations, {r[part + '_wall']:.1f} s "
                      f"({r[part + '_wall_ratio']:.3f} of the reference's; whole quench {r['quench_wall_ratio']:.3f}); "
                      f"phi_j {r['phi_j_diff']:+.2e} ({r['phi_j_diff_over_spread']:+.2f} of the spread), phi0 "
                      f"{r['phi0_diff']:+.2e}, Z {r['z_diff']:+.3f}, G0 {r['g0_diff']:+.3g} "
                      f"({r['g0_diff_over_spread']:+.2f} of the spread); curve D = {r['curve_distance']:.2f} SE, "
                      f"paths part at eps = "
                      f"{', '.join('never' if not math.isfinite(e) else f'{e:g}' for e in r['diverge_eps'])}; "
                      f"nu {r['nu']:.3f} vs {r['nu_ref']:.3f} (z {r['nu_z']:+.2f}), eps_peak z {r['eps_Y_z']:+.2f}, "
                      f"sigma_peak z {r['sigma_Y_z']:+.2f}, eps_b z {r['eps_b_z']:+.2f}")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(dict(description=__doc__.split("\n")[0], study=study, steps=STEPS,
                                               max_strain=MAX_STRAIN, reference=vals[0], rows=rows,
                                               time=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())), indent=1))
    print(f"wrote {args.json}")
    if rows:
        plot(rows, curves_all, Path(args.json).with_suffix(".png"), study)
    return 0


def _compare(both, study, value, is_ref, p0, pg) -> dict:
    """One variant against the reference on the same states (``both``: [(ref, variant)])."""
    part = _part(study)
    ref = [r for r, _ in both]
    var = [v for _, v in both]
    rc = [(r["strain"], r["stress"]) for r in ref]
    vc = [(v["strain"], v["stress"]) for v in var]
    dist = M.curve_distance_over_sem(rc, vc, rc[0][0])
    obs_r, meth_r = _observables(rc)
    obs_v, meth_v = _observables(vc)
    row = {"p0": p0, "phi_g": pg, study: value, "states": len(both),
           f"{part}_minimizations": float(np.mean([v[f"{part}_minimizations"] for v in var])),
           f"{part}_wall": float(np.mean([v[f"{part}_wall"] for v in var])),
           f"{part}_wall_ratio": float(np.sum([v[f"{part}_wall"] for v in var]) / np.sum([r[f"{part}_wall"] for r in ref])),
           "quench_wall": float(np.mean([v["quench_wall"] for v in var])),
           "quench_wall_ratio": float(np.sum([v["quench_wall"] for v in var]) / np.sum([r["quench_wall"] for r in ref])),
           "curve_distance": dist["total"], "curve_rel_diff": dist["rel_diff"],
           # (per state: the first strain where the two curves differ by > 1e-3 of the reference's
           # largest stress, i.e. where the two protocols' paths part)
           "diverge_eps": [M.divergence_strain((r["strain"], r["stress"]), (v["strain"], v["stress"]), 1e-3)
                           for r, v in both],
           "yield_method": meth_v, "yield_method_ref": meth_r}
    for k in ("phi_j", "phi0", "z", "g0", "pressure"):   # paired: the same state, two protocols
        d = np.array([v[k] - r[k] for r, v in both])
        spread = np.std([r[k] for r in ref], ddof=1)
        row[f"{k}_diff"] = float(np.mean(d))
        row[f"{k}_diff_sem"] = 0.0 if is_ref else float(np.std(d, ddof=1) / np.sqrt(d.size))
        row[f"{k}_diff_over_spread"] = float(np.mean(d) / spread) if spread > 0 else math.nan
    for k in ("nu", "eps_Y", "sigma_Y", "eps_b"):
        row[k], row[f"{k}_err"] = obs_v[k], obs_v[f"{k}_err"]
        row[f"{k}_ref"], row[f"{k}_ref_err"] = obs_r[k], obs_r[f"{k}_err"]
        row[f"{k}_z"] = M.difference_z(obs_v[k], obs_r[k], obs_r[f"{k}_err"], obs_v[f"{k}_err"])
    return row


def plot(rows, curves_all, path: Path, study="dphi_p"):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    part = _part(study)
    ref = STUDIES[study]["values"][0]
    groups = sorted({(r["p0"], r["phi_g"]) for r in rows})
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    marks = {"curve_distance": ("curve D (SE)", "o"), "nu_z": ("|z| nu", "s"), "eps_Y_z": ("|z| eps_peak", "^"),
             "sigma_Y_z": ("|z| sigma_peak", "v"), "g0_diff_over_spread": ("|dG0| / spread", "D"),
             "phi_j_diff_over_spread": ("|d phi_j| / spread", "x")}
    for i, (p0, pg) in enumerate(groups):
        rs = sorted([r for r in rows if (r["p0"], r["phi_g"]) == (p0, pg) and r[study] != ref], key=lambda r: r[study])
        for k, (label, m) in marks.items():
            if study == "dphi_p" and k == "phi_j_diff_over_spread":
                continue   # (the same phi_j by construction)
            ys = [abs(r[k]) if math.isfinite(r[k]) else np.nan for r in rs]
            ax[0].plot([r[f"{part}_wall_ratio"] for r in rs], ys, m + ("-", "--", ":", "-.")[i % 4],
                       label=f"{label}, P0 {p0:g}, phi_g {pg:g}", alpha=0.8)
            for r, y in zip(rs, ys):
                ax[0].annotate(f"{r[study]:g}", (r[f"{part}_wall_ratio"], y), fontsize=6)
    ax[0].axhline(1.0, color="k", lw=0.8, ls=":")
    ax[0].set_xscale("log")
    ax[0].set_xlabel(f"{'compression' if part == 'compress' else 'jamming search'} wall time / the paper's "
                     f"{study} = {ref:g}")
    ax[0].set_ylabel("error in standard errors")
    ax[0].set_title(f"{study}: cost against error (labels: {study})")
    ax[0].legend(fontsize=5, ncol=2)
    p0s, pgs = min(p for p, _ in groups), max(g for _, g in groups)   # (near jamming where the study has it)
    for (p0, pg, v), cs in sorted(curves_all.items()):
        if (p0, pg) != (p0s, pgs):
            continue
        x = cs[0][0]
        ax[1].plot(x, np.nanmean(M.ensemble_on_grid(cs, x), axis=0), label=f"{study} {v:g}")
    ax[1].set_xlabel("strain")
    ax[1].set_ylabel("mean stress")
    ax[1].set_title(f"average curves, P0 = {p0s:g}, phi_g = {pgs:g}")
    ax[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    for name in ("run", "analyse"):
        p = sub.add_parser(name)
        p.add_argument("--study", choices=sorted(STUDIES), default="dphi_p")
        p.add_argument("--out", default=str(OUT), help="variant stores (gitignored)")
        p.add_argument("--states", default=str(B.OUT), help="the atlas' folder holding states/ (made if missing)")
        p.add_argument("--phi-g", type=float, nargs="+", default=B.DEFAULTS["phi_g"])
        p.add_argument("--samples", type=int, default=B.DEFAULTS["samples"])
        p.add_argument("--values", type=float, nargs="+", default=None,
                       help="the study's step values; the first is the reference (default: the study's own)")
        if name == "run":
            p.add_argument("--workers", type=int, default=1, help="Dask LocalCluster workers (0: in this process)")
        else:
            p.add_argument("--json", default=None, help="default benchmarks/results/quench_fidelity[_<study>].json")
    args = ap.parse_args(argv)
    if args.values is None:
        args.values = list(STUDIES[args.study]["values"])
    for v in args.values:
        if not (v > 0 and math.isfinite(v)):
            raise SystemExit(f"error: --values must be finite numbers > 0, got {v}")
    if args.study == "dphi0" and min(args.values) <= B.DEFAULTS["dphi_min"]:
        raise SystemExit(f"error: --values (dphi0) must exceed dphi_min = {B.DEFAULTS['dphi_min']:g}")
    if args.cmd == "analyse" and args.json is None:
        suffix = "" if args.study == "dphi_p" else f"_{args.study}"
        args.json = str(HERE / "results" / f"quench_fidelity{suffix}.json")
    return run(args) if args.cmd == "run" else analyse(args)


if __name__ == "__main__":
    sys.exit(main())
