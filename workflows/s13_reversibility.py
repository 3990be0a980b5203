"""Scene Fig. S13 (SM S6 "Reversibility of shear hardening"): loading up to a reversal strain
eps_r and unloading back to eps = 0, for several eps_r below and above yielding; the residual
stress at eps = 0 after unloading tells elastic (reversible) from plastic.

Pipeline per sample (resumable): `granshear.pipeline.sample_task` (swap MC at phi_g -> quench to
P0 -> AQS loading to max(eps_r), snapshots at every eps_r), then for every eps_r an unloading
path eps_r -> 0 with `granshear.shear.cycle(snapshot, eps_r, waypoints=[eps_r, 0])` (run
``unload_<eps_r>`` in the sample's store). The loading branch is the AQS curve itself, so
loading is done once, not once per eps_r. Residual stress = sigma(0) after unloading minus
sigma(0) before loading.

Presets (--preset; override with --set KEY=VALUE or --config FILE.toml):
  small : N = 64, phi_g = 0.62, 4 samples, eps_r = 0.03 ... 0.3, d_eps = 2e-3 (~2 min on a core)
  paper : N = 8000, phi_g = 0.643, P0 = 1e-2, eps_r = 0.06, 0.08, 0.10, 0.11, 0.12, 0.13, 0.14,
          0.18 (Fig. S13), d_eps = 1e-4, 8 samples (the paper does not state its sample count)

Outputs in --out: samples/*.h5, figS13_reversibility.png, table.csv, summary.json, report.md.
"""
from __future__ import annotations

import csv
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

PRESETS = {
    "small": dict(n=64, d=3, phi_g=0.62, p0=1e-2, samples=4, sweeps=2000, eps_r=[0.03, 0.06, 0.1, 0.15, 0.2, 0.3],
                  step=2e-3, c=0.98, dphi0=1e-3, dphi_min=1e-5, dphi_p=1e-4, tol=1e-11),
    "paper": dict(n=8000, d=3, phi_g=0.643, p0=1e-2, samples=8, sweeps=100000,
                  eps_r=[0.06, 0.08, 0.10, 0.11, 0.12, 0.13, 0.14, 0.18], step=1e-4, c=0.98, dphi0=1e-4,
                  dphi_min=1e-6, dphi_p=1e-5, tol=1e-11),
}


def tasks_for(p: dict) -> list:
    er = sorted(float(e) for e in p["eps_r"])
    return [dict(key=f"phig{p['phi_g']:g}_s{s}", n=p["n"], d=p["d"], phi_g=p["phi_g"], sweeps=p["sweeps"], p0=p["p0"],
                 max_strain=er[-1], step=p["step"], seed=s, tol=p["tol"], dphi0=p["dphi0"], dphi_min=p["dphi_min"],
                 dphi_p=p["dphi_p"], snapshot_strains=er) for s in range(p["samples"])]


def estimate_core_seconds(p: dict) -> float:
    """`estimate_sample_seconds` of the loading pipeline plus the unloading legs (AQS cost per
    strain of the same model: estimate(max_strain = sum eps_r) - estimate(max_strain = 0))."""
    from granshear.pipeline import estimate_sample_seconds

    tot = 0.0
    for t in tasks_for(p):
        t = {k: v for k, v in t.items() if k != "key"}
        tot += estimate_sample_seconds(t)
        q = dict(t, phi_g=None, snapshot_strains=())
        tot += estimate_sample_seconds(dict(q, max_strain=sum(p["eps_r"]))) - estimate_sample_seconds(
            dict(q, max_strain=0.0))
    return tot


def _label(e):
    return f"unload_{e:.4f}".replace(".", "p")


def s13_task(task: dict, path) -> dict:
    from granshear.pipeline import sample_task
    from granshear.shear import cycle, total_strain
    from granshear.store import Store

    summary = sample_task(task, path)
    st = Store(path)
    snaps = {}
    for lab in st.run_packings("shear"):
        if lab.startswith("step") or lab == "final":
            pk = st.read_run_packing("shear", lab)
            snaps[round(total_strain(pk), 8)] = pk
    res = {}
    for e in task["snapshot_strains"]:
        pk = snaps[round(float(e), 8)]
        r = cycle(pk, float(e), task["step"], waypoints=[total_strain(pk), 0.0], tol=task["tol"], store=st,
                  run=_label(e), resume=True)
        res[f"{e:g}"] = float(r.stress[-1])
    summary["unloaded_stress_at_0"] = res
    st.create_run("s13", "s13", {k: v for k, v in task.items() if k != "key"}, overwrite=True)
    st.finish_run("s13", summary)
    return summary


def main(argv=None):
    from granshear.analysis import average_curves, yield_point
    from granshear.ensemble import run_ensemble
    from granshear.store import Store
    from granshear.workflow import format_cost, prepare_out, resolve_params, scene_parser, write_report

    ap = scene_parser(__doc__, PRESETS, "runs/s13_reversibility")
    p, args = resolve_params(ap, PRESETS, argv)
    tasks = tasks_for(p)
    workers = 1 if args.serial else (args.workers or os.cpu_count() or 1)
    print(f"s13_reversibility, preset '{p['preset']}': {len(tasks)} samples, N = {p['n']}, eps_r = {p['eps_r']}")
    print(format_cost(estimate_core_seconds(p), len(tasks), workers))
    if args.estimate_only:
        return 0
    out = prepare_out(args.out, p)
    t0 = time.perf_counter()
    run_ensemble(s13_task, tasks, out / "samples", serial=args.serial, n_workers=args.workers,
                 scheduler=args.scheduler, run_name="s13")
    print(f"samples done in {time.perf_counter() - t0:.0f} s")
    load, unload = [], {float(e): [] for e in p["eps_r"]}
    for t in tasks:
        st = Store(out / "samples" / f"{t['key']}.h5", create=False)
        lg = st.read_log("shear")
        load.append((lg["strain"], lg["stress"]))
        for e in unload:
            u = st.read_log(_label(e))
            unload[e].append((u["strain"][::-1], u["stress"][::-1], float(lg["stress"][0])))
    avg = average_curves(load)
    try:
        yp = yield_point(avg.strain, avg.mean, c=p["c"], n_boot=0)
        eps_Y, sig_Y, ymsg = yp.eps_Y, yp.sigma_Y, ""
    except ValueError as exc:
        # noisy small-N curves: fall back to the largest stress of the average curve (labelled so)
        k = int(np.argmax(avg.mean))
        eps_Y, sig_Y = float(avg.strain[k]), float(avg.mean[k])
        ymsg = (f" -- NOT the fitted yield point ({exc}); the raw maximum of the average curve is used instead"
                if k < len(avg.mean) - 1 else f" (yield point not determined: {exc})")
        if k == len(avg.mean) - 1:
            eps_Y, sig_Y = math.nan, math.nan
    rows, ucurves = [], {}
    for e, cs in sorted(unload.items()):
        ua = average_curves([(x, y) for x, y, _ in cs])
        ucurves[e] = ua
        resid = np.array([y[0] - s0 for x, y, s0 in cs])
        # hysteresis: mean |sigma_unload - sigma_load| over the unloading path, relative to sigma(eps_r)
        li = np.interp(ua.strain, avg.strain, avg.mean)
        smax = float(np.interp(e, avg.strain, avg.mean))
        hyst = float(np.mean(np.abs(ua.mean - li)) / smax) if smax > 0 else math.nan
        rows.append(dict(eps_r=e, below_eps_Y=bool(e < eps_Y) if np.isfinite(eps_Y) else "n/a",
                         sigma_at_eps_r=smax, residual_stress=float(resid.mean()),
                         residual_stress_sem=float(resid.std(ddof=1) / math.sqrt(len(resid))) if len(resid) > 1
                         else math.nan, residual_over_sigma_r=float(resid.mean() / smax) if smax > 0 else math.nan,
                         rel_hysteresis=hyst))
    figs = plot(avg, ucurves, rows, eps_Y, sig_Y, p, out)
    with open(out / "table.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    verdict = (f"eps_Y = {eps_Y:.4g}, sigma_Y = {sig_Y:.4g} (c = {p['c']}){ymsg}. Residual stress after unloading "
               "(in units of sigma(eps_r)): " + ", ".join(f"eps_r = {r['eps_r']:g}: {r['residual_over_sigma_r']:.3g}"
                                                            for r in rows))
    (out / "summary.json").write_text(json.dumps(dict(rows=rows, eps_Y=eps_Y, sigma_Y=sig_Y, verdict=verdict),
                                                 indent=1, default=str))
    write_report(out, "Fig. S13 — reversibility of shear hardening", p, [
        ("Loading and unloading", "Loading: average AQS curve (dashed; the yield point as a circle). Unloading "
         "from each eps_r (solid), averaged over samples. Right: residual stress sigma(0) after unloading minus "
         "sigma(0) before loading (mean +- SEM over samples) against eps_r. rel_hysteresis = mean |sigma_unload - "
         f"sigma_load| / sigma(eps_r). {verdict}", figs, rows)])
    print(verdict)
    print(f"report: {out / 'report.md'}")
    return 0


def plot(avg, ucurves, rows, eps_Y, sig_Y, p, out: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    ax[0].plot(avg.strain, avg.mean, "k--", lw=1.2, label="loading")
    if np.isfinite(eps_Y):
        ax[0].plot(eps_Y, sig_Y, "ko", mfc="none", ms=8, label="$\\{\\epsilon_Y, \\sigma_Y\\}$")
    es = sorted(ucurves)
    for i, e in enumerate(es):
        c = plt.cm.plasma(i / max(len(es) - 1, 1) * 0.9)
        ax[0].plot(ucurves[e].strain, ucurves[e].mean, "-", color=c, label=f"unloading, $\\epsilon_r$ = {e:g}")
    ax[0].set(xlabel="strain $\\epsilon$", ylabel="shear stress $\\sigma$ (units $k_v/D^3$)",
              title=f"$P_0$ = {p['p0']:g}, $\\varphi_g$ = {p['phi_g']:g}, N = {p['n']}")
    ax[0].legend(fontsize=7)
    er = np.array([r["eps_r"] for r in rows])
    sem = np.nan_to_num([r["residual_stress_sem"] for r in rows])
    ax[1].errorbar(er, [r["residual_stress"] for r in rows], yerr=sem, fmt="o-", color="C3")
    ax[1].axhline(0, color="k", lw=0.5)
    if np.isfinite(eps_Y):
        ax[1].axvline(eps_Y, color="k", ls=":", label="$\\epsilon_Y$")
        ax[1].legend(fontsize=8)
    ax[1].set(xlabel="reversal strain $\\epsilon_r$",
              ylabel="residual stress $\\sigma_{after}(0) - \\sigma_{before}(0)$")
    fig.tight_layout()
    f = out / "figS13_reversibility.png"
    fig.savefig(f, dpi=120)
    plt.close(fig)
    return [f]


if __name__ == "__main__":
    from granshear.workflow import run_scene

    sys.exit(run_scene(main))
