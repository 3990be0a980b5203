"""Scene Fig. S15 (SM S6 "Shear hardening in mechanically trained systems"): stress-strain
curves of systems annealed by cyclic shear instead of swap MC, and their non-linear exponent nu,
next to untrained controls.

Pipeline per sample (resumable):
  trained : random packing at phi0 (0.66, minimised) -> `granshear.shear.mechanical_anneal`
            (cycles 0 -> strain_max -> -strain_max -> 0 at constant volume until the system stays
            unjammed during a whole cycle, then compression by dphi_p to P0; run ``anneal``) ->
            AQS (run ``shear``)
  control : the same random packing at phi0 quenched to P0 directly (`pipeline.sample_task`,
            phi_g unset) -> AQS
Killed and restarted with the same --out, finished samples are skipped (AQS resumes).

Presets (--preset; override with --set KEY=VALUE or --config FILE.toml):
  small : N = 64, phi0 = 0.652, 3 trained + 3 control samples, anneal step 5e-3, at most 20
          cycles, AQS d_eps = 2e-3 to 0.2
  paper : N = 2000, phi0 = 0.66, strain_max = 0.05, anneal step 1e-3, up to 1000 cycles,
          compression 1e-5 to P0 = 1e-2, AQS d_eps = 1e-4 to 0.3, 4 samples of each (the paper
          shows one curve)

Outputs in --out: samples/*.h5, figS15_mechanical_annealing.png, table.csv, summary.json, report.md.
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
    # small: N = 64 random packings jam at phi_J ~ 0.646 (not 0.655), so phi0 = 0.652 keeps the paper's distance
    # phi0 - phi_J ~ 0.005; at phi0 = 0.66 ten cycles never unjammed them (measured)
    "small": dict(n=64, d=3, phi0=0.652, p0=1e-2, samples=3, strain_max=0.05, anneal_step=5e-3, max_cycles=20,
                  e_jam=1e-13, max_strain=0.2, step=2e-3, eps_min=1e-2, x=0.9, dphi0=1e-3, dphi_min=1e-5, dphi_p=1e-4,
                  tol=1e-11),
    "paper": dict(n=2000, d=3, phi0=0.66, p0=1e-2, samples=4, strain_max=0.05, anneal_step=1e-3, max_cycles=1000,
                  e_jam=1e-13, max_strain=0.3, step=1e-4, eps_min=1e-2, x=0.9, dphi0=1e-4, dphi_min=1e-6,
                  dphi_p=1e-5, tol=1e-11),
}


def tasks_for(p: dict) -> list:
    out = []
    for kind in ("trained", "control"):
        for s in range(p["samples"]):
            t = dict(key=f"{kind}_s{s}", kind=kind, n=p["n"], d=p["d"], phi_start=p["phi0"], p0=p["p0"],
                     max_strain=p["max_strain"], step=p["step"], seed=s, tol=p["tol"], dphi0=p["dphi0"],
                     dphi_min=p["dphi_min"], dphi_p=p["dphi_p"])
            if kind == "trained":
                t.update(strain_max=p["strain_max"], anneal_step=p["anneal_step"], max_cycles=p["max_cycles"],
                         e_jam=p["e_jam"])
            out.append(t)
    return out


def estimate_core_seconds(p: dict) -> float:
    """Controls: `estimate_sample_seconds`. Trained: the AQS part of the same model plus, as an
    upper bound, all ``max_cycles`` cycles of 4 strain_max/anneal_step minimisations, each
    costed as a near-jamming AQS step (unjammed states halt early, so usually much less)."""
    from granshear.pipeline import estimate_sample_seconds

    tot = 0.0
    for t in tasks_for(p):
        base = dict(n=t["n"], d=t["d"], phi_g=None, phi_start=t["phi_start"], p0=t["p0"], max_strain=t["max_strain"],
                    step=t["step"], dphi0=t["dphi0"], dphi_min=t["dphi_min"], dphi_p=t["dphi_p"])
        tot += estimate_sample_seconds(base)
        if t["kind"] == "trained":
            path = t["max_cycles"] * 4 * t["strain_max"]
            a = dict(base, max_strain=path, step=t["anneal_step"])
            tot += estimate_sample_seconds(a) - estimate_sample_seconds(dict(a, max_strain=0.0))
    return tot


def s15_task(task: dict, path) -> dict:
    from granshear.packing import random_packing
    from granshear.pipeline import sample_task
    from granshear.shear import aqs, mechanical_anneal
    from granshear.store import Store

    t = {k: v for k, v in task.items() if k != "kind"}
    st = Store(path)
    if task["kind"] == "control":
        summary = sample_task(t, path)
        summary["kind"] = "control"
    else:
        if st.has_run("anneal"):  # a stored stage is reused only if made for this task (keys listed)
            st.require_params("anneal", {k: v for k, v in task.items() if k != "key"}, kind="anneal")
        if st.has_run("anneal") and st.run_attrs("anneal").get("complete"):
            a = st.run_attrs("anneal")["result"]
            pk = st.read_run_packing("anneal", "p0")
        else:
            start = random_packing(t["n"], t["d"], t["phi_start"], seed=t["seed"])
            r = mechanical_anneal(start, t["strain_max"], t["anneal_step"], max_cycles=int(t["max_cycles"]),
                                  e_jam=t["e_jam"], p0=t["p0"], dphi=t["dphi_p"], tol=t["tol"],
                                  allow_unconverged=True)  # kept, flagged: the table's `converged` column
            a = dict(cycles=int(r.cycles), converged=bool(r.converged), phi=float(r.phi), pressure=float(r.pressure),
                     max_energy_last_cycle=float(r.max_energy_per_cycle[-1]))
            st.create_run("anneal", "anneal", {k: v for k, v in task.items() if k != "key"}, overwrite=True)
            st.finish_run("anneal", a, snapshots={"p0": r.packing, "unjammed": r.packing_unjammed})
            pk = r.packing
        sh = aqs(pk, t["max_strain"], t["step"], tol=t["tol"], store=st, run="shear", resume=True)
        summary = dict(key=task["key"], kind="trained", seed=t["seed"], p0=t["p0"], n=t["n"], phi0=a["phi"],
                       pressure=a["pressure"], cycles=a["cycles"], converged=a["converged"],
                       stress_max=float(np.max(sh.stress)), n_steps=int(sh.n_steps))
    st.create_run("s15", "s15", {k: v for k, v in task.items() if k != "key"}, overwrite=True)
    st.finish_run("s15", summary)
    return summary


def main(argv=None):
    from granshear.analysis import average_curves, fit_nonlinear_exponent
    from granshear.ensemble import run_ensemble
    from granshear.store import Store
    from granshear.workflow import format_cost, prepare_out, resolve_params, scene_parser, write_report

    ap = scene_parser(__doc__, PRESETS, "runs/s15_mechanical_annealing")
    p, args = resolve_params(ap, PRESETS, argv)
    tasks = tasks_for(p)
    workers = 1 if args.serial else (args.workers or os.cpu_count() or 1)
    print(f"s15_mechanical_annealing, preset '{p['preset']}': {len(tasks)} samples, N = {p['n']}")
    print(format_cost(estimate_core_seconds(p), len(tasks), workers) + " (annealing costed at max_cycles: an upper "
          "bound)")
    if args.estimate_only:
        return 0
    out = prepare_out(args.out, p)
    t0 = time.perf_counter()
    summaries = run_ensemble(s15_task, tasks, out / "samples", serial=args.serial, n_workers=args.workers,
                             scheduler=args.scheduler, run_name="s15")
    print(f"samples done in {time.perf_counter() - t0:.0f} s")
    curves = {"trained": [], "control": []}
    for t in tasks:
        lg = Store(out / "samples" / f"{t['key']}.h5", create=False).read_log("shear")
        curves[t["kind"]].append((lg["strain"], lg["stress"]))
    rows, res = [], {}
    for kind, cs in curves.items():
        avg = average_curves(cs)
        r = dict(avg=avg, single=cs)
        nus = []
        for x, y in cs:
            try:
                nus.append(fit_nonlinear_exponent(x, y, eps_min=p["eps_min"], x=p["x"]).nu)
            except ValueError:
                pass
        try:
            f = fit_nonlinear_exponent(avg.strain, avg.mean, eps_min=p["eps_min"], x=p["x"])
            r.update(nu=f.nu, nu_err=f.nu_err, fit=f)
        except ValueError as exc:
            r.update(nu=math.nan, nu_err=math.nan, fit=None, msg=str(exc))
        res[kind] = r
        ss = [s for s in summaries if s.get("kind") == kind]
        rows.append(dict(kind=kind, samples=len(cs), nu_avg_curve=r["nu"], nu_err=r["nu_err"],
                         nu_single_mean=float(np.mean(nus)) if nus else math.nan,
                         nu_single_sem=float(np.std(nus, ddof=1) / math.sqrt(len(nus))) if len(nus) > 1 else math.nan,
                         cycles_mean=float(np.mean([s["cycles"] for s in ss])) if kind == "trained" else 0.0,
                         converged=f"{sum(bool(s['converged']) for s in ss)}/{len(ss)}" if kind == "trained" else "-",
                         phi_start=float(np.mean([s.get("phi0", s.get("phi_j", math.nan)) for s in ss])),
                         P_start=float(np.mean([s.get("pressure", math.nan) for s in ss]))))
    figs = plot(res, p, out)
    with open(out / "table.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    tr, co = res["trained"], res["control"]
    verdict = (f"nu (average curve): trained {tr['nu']:.3g} +- {tr['nu_err']:.2g}, control {co['nu']:.3g} +- "
               f"{co['nu_err']:.2g}; shear hardening (nu > 1) in trained systems: "
               f"{'yes' if tr['nu'] - 2 * tr['nu_err'] > 1 else 'not resolved'} (annealing converged in "
               f"{rows[0]['converged']} trained samples; small-N controls unjam under shear, so their nu fit is not "
               "meaningful when the average curve is ~0 over the fit window)")
    (out / "summary.json").write_text(json.dumps(dict(rows=rows, summaries=summaries, verdict=verdict), indent=1,
                                                 default=str))
    write_report(out, "Fig. S15 — shear hardening in mechanically trained systems", p, [
        ("Stress–strain curves", "Single samples (thin) and averages (bold) of trained (cyclic-shear annealed) "
         f"and control (directly quenched) packings at P0 = {p['p0']:g}; dashed: sigma ~ eps^nu fits of the average "
         f"curves (eps >= {p['eps_min']}, sigma < {p['x']} sigma_max); right: log-log. phi_start: packing fraction "
         f"at P0 (trained) / phi_j (control); P_start: pressure at eps = 0 (a trained sample whose cycles did not "
         f"converge stays jammed and starts above P0). {verdict}", figs, rows)])
    print(verdict)
    print(f"report: {out / 'report.md'}")
    return 0


def plot(res, p, out: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    for kind, c in (("trained", "C3"), ("control", "C0")):
        r = res[kind]
        for x, y in r["single"]:
            ax[0].plot(x, y, color=c, lw=0.5, alpha=0.5)
        for a in ax:
            a.plot(r["avg"].strain, r["avg"].mean, color=c, lw=2,
                   label=f"{kind}" + (f", $\\nu$ = {r['nu']:.2f}" if np.isfinite(r["nu"]) else ""))
            if r["fit"] is not None:
                lo, hi = r["fit"].eps_window
                xx = np.linspace(lo, hi, 50)
                a.plot(xx, r["fit"].predict(xx), "k--", lw=0.8)
    ax[0].set(xlabel="strain $\\epsilon$", ylabel="shear stress $\\sigma$ (units $k_v/D^3$)",
              title=f"mechanically trained, $P_0$ = {p['p0']:g}, N = {p['n']}")
    ymax = max(float(np.nanmax(res[k]["avg"].mean)) for k in res)
    ymax = max(ymax, max(float(np.nanmax(y)) for k in res for _, y in res[k]["single"]))
    ax[0].set_ylim(min(0.0, ax[0].get_ylim()[0]), 1.1 * ymax)
    ax[1].set(xscale="log", yscale="log", xlabel="strain $\\epsilon$", ylabel="$\\sigma$", title="log-log")
    ax[1].set_xlim(left=p["step"])
    ax[1].set_ylim(bottom=1e-5)
    for a in ax:
        a.legend(fontsize=8)
    fig.tight_layout()
    f = out / "figS15_mechanical_annealing.png"
    fig.savefig(f, dpi=120)
    plt.close(fig)
    return [f]


if __name__ == "__main__":
    from granshear.workflow import run_scene

    sys.exit(run_scene(main))
