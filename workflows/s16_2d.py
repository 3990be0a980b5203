"""Scene Fig. S16 (SM S7): stress-strain curves of the 2D frictionless model, soft disks with
P(D) ~ D^-2, D_min/D_max = 0.45 (`granshear.packing.default_distribution(2)`), at P0 = 1e-2 (A,
shear hardening) and P0 = 1e2 (B, over-compressed), yield points at sigma_Y = c sigma_max
(c = 0.98) and the exponent nu.

Pipeline per sample (`granshear.pipeline.sample_task`, resumable): preparation -> quench to
P0 -> AQS. The paper does not state how its 2D samples were prepared; ``phi_g`` lists the
preparations: 0 = a random start at ``phi_start`` quenched directly, > 0 = swap MC of hard disks
at that phi_g first. Killed and restarted with the same --out, finished samples are skipped.

Presets (--preset; override with --set KEY=VALUE or --config FILE.toml):
  small : N = 64, random start and swap MC at phi_g = 0.80, 3 samples each, P0 = 1e-2 and 10,
          d_eps = 2e-3 to 0.25
  paper : N = 4000, 24 samples per P0 (the paper), P0 = 1e-2 and 1e2 (the paper's values; 1e2 is
          unreachable in granshear's pressure units, see P0_MAX_2D: run it with --set p0=[0.01,10.0]),
          d_eps = 1e-4 to 0.4, compression 1e-5

Outputs in --out: samples/*.h5, figS16_2d.png, table.csv, summary.json, report.md.
"""
from __future__ import annotations

import csv
import json
import os
import sys
import time
from pathlib import Path

import numpy as np


PRESETS = {
    # small: P0 = 10 instead of the paper's 1e2 (unreachable here, see P0_MAX_2D)
    "small": dict(n=64, d=2, phi_g=[0.0, 0.80], phi_start=0.80, p0=[1e-2, 10.0], samples=3, sweeps=2000,
                  max_strain=0.25, step=2e-3, eps_min=1e-2, x=0.9, c=0.98, dphi0=1e-3, dphi_min=1e-5, dphi_p=1e-4,
                  tol=1e-11),
    "paper": dict(n=4000, d=2, phi_g=[0.0, 0.80], phi_start=0.80, p0=[1e-2, 1e2], samples=24, sweeps=100000,
                  max_strain=0.4, step=1e-4, eps_min=1e-2, x=0.9, c=0.98, dphi0=1e-4, dphi_min=1e-6, dphi_p=1e-5,
                  tol=1e-11),
}


# NOTE measured (N = 64 disks, k_v = 1e3, random start at 0.80): phi_j = 0.832, P = 1 at phi = 0.837 and
# P = 10 at phi = 0.864, i.e. P ~ 330 (phi - phi_j); P0 = 1e2 would need phi ~ 1.13 > 1 (the quench stops
# with "phi must be in (0, 1)"). The paper's 2D P0 = 1e2 must be in another pressure unit; until that is
# settled, runs with P0 above this bound are refused (estimates still print).
P0_MAX_2D = 50.0


def _prep(pg):
    return "random" if not pg else f"phig{pg:g}"


def tasks_for(p):
    tasks = []
    for p0 in p["p0"]:
        for pg in p["phi_g"]:
            for s in range(p["samples"]):
                tasks.append(dict(key=f"P{p0:g}_{_prep(pg)}_s{s}", n=p["n"], d=p["d"], phi_g=(pg or None),
                                  phi_start=p["phi_start"], sweeps=p["sweeps"], p0=p0, max_strain=p["max_strain"],
                                  step=p["step"], seed=s, tol=p["tol"], dphi0=p["dphi0"], dphi_min=p["dphi_min"],
                                  dphi_p=p["dphi_p"]))
    return tasks


def estimate_core_seconds(p):
    """`granshear.pipeline.estimate_sample_seconds` (fitted to 3D runs; applied to disks as a
    rough figure)."""
    from granshear.pipeline import estimate_sample_seconds

    return sum(estimate_sample_seconds({k: v for k, v in t.items() if k != "key"}) for t in tasks_for(p))


def main(argv=None):
    from granshear.ensemble import run_ensemble
    from granshear.pipeline import sample_task
    from granshear.store import Store
    from granshear.workflow import format_cost, prepare_out, resolve_params, scene_parser, write_report

    ap = scene_parser(__doc__, PRESETS, "runs/s16_2d")
    p, args = resolve_params(ap, PRESETS, argv)
    if p["d"] != 2:
        ap.error("s16_2d is the 2D model: d must be 2")
    tasks = tasks_for(p)
    workers = 1 if args.serial else (args.workers or os.cpu_count() or 1)
    print(f"s16_2d, preset '{p['preset']}': {len(tasks)} samples, N = {p['n']} disks, P0 = {p['p0']}")
    print(format_cost(estimate_core_seconds(p), len(tasks), workers))
    if args.estimate_only:
        return 0
    if max(p["p0"]) > P0_MAX_2D:
        raise SystemExit(f"error: P0 = {max(p['p0']):g} is out of reach for 2D harmonic disks with k_v = 1e3 "
                         f"(measured P ~ 330 (phi - phi_j): P0 = 1e2 needs phi > 1); use P0 <= {P0_MAX_2D:g}, "
                         "e.g. --set p0=[0.01,10.0] (see the NOTE at P0_MAX_2D)")
    out = prepare_out(args.out, p)
    t0 = time.perf_counter()
    summaries = run_ensemble(sample_task, tasks, out / "samples", serial=args.serial, n_workers=args.workers,
                             scheduler=args.scheduler, run_name="sample")
    print(f"samples done in {time.perf_counter() - t0:.0f} s")
    groups = {}
    for t in tasks:
        lg = Store(out / "samples" / f"{t['key']}.h5", create=False).read_log("shear")
        groups.setdefault((t["p0"], t["phi_g"] or 0.0), []).append((lg["strain"], lg["stress"]))
    from granshear.analysis import analyse_group

    results = {k: analyse_group(c, eps_min=p["eps_min"], x=p["x"], c=p["c"], yield_fallback="raw_max").as_dict()
               for k, c in sorted(groups.items())}
    rows = []
    for (p0, pg), r in results.items():
        phij = [s["phi_j"] for s in summaries if s["p0"] == p0 and (s["phi_g"] or 0.0) == pg]
        rows.append(dict(P0=p0, preparation=_prep(pg), samples=r["n_samples"], phi_j=float(np.mean(phij)),
                         nu=r["nu"], nu_err=r["nu_err"], eps_Y=r["eps_Y"], eps_Y_err=r["eps_Y_err"],
                         sigma_Y=r["sigma_Y"], sigma_Y_err=r["sigma_Y_err"],
                         yield_method=r["yield_method"], eps_b=r["eps_b"], eps_b_err=r["eps_b_err"],
                         error_method=r["error_method"]))
    figs = plot(results, p, out)
    with open(out / "table.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    verdict = "; ".join(f"P0 = {r['P0']:g}, {r['preparation']}: nu = {r['nu']:.3g} +- {r['nu_err']:.2g}, "
                        f"eps_Y = {r['eps_Y']:.3g} +- {r['eps_Y_err']:.2g}" for r in rows)
    (out / "summary.json").write_text(json.dumps(dict(rows=rows, verdict=verdict), indent=1, default=str))
    write_report(out, "Fig. S16 — 2D frictionless model", p, [
        ("Stress–strain curves", f"(A) P0 = {p['p0'][0]:g} and (B) P0 = {p['p0'][-1]:g} (paper: 1e-2 and 1e2, "
         "see the NOTE in the script): averages over samples (shaded: SEM), yield points "
         f"(circles) at sigma = {p['c']} sigma_max (errors: bootstrap over samples, error_method 'fit': fewer "
         "than 3 samples, the fits' own errors; yield_method 'raw max': the polynomial fit failed on a noisy "
         "small-N curve and the largest point of the average curve is shown instead); insets log-log. "
         f"nu fitted in eps >= {p['eps_min']}, sigma < {p['x']} sigma_max (error: the larger of the fit's and "
         "the bootstrap's). "
         f"{verdict}", figs, rows)])
    print(verdict)
    print(f"report: {out / 'report.md'}")
    return 0


def plot(results, p, out: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p0s = sorted({k[0] for k in results})
    fig, axes = plt.subplots(1, len(p0s), figsize=(5.5 * len(p0s), 4.2), squeeze=False)
    for j, (ax, p0) in enumerate(zip(axes[0], p0s)):
        keys = sorted(k for k in results if k[0] == p0)
        ins = ax.inset_axes([0.62, 0.1, 0.35, 0.35])
        for i, k in enumerate(keys):
            r = results[k]
            c = f"C{i}"
            lab = f"{_prep(k[1])}" + (f", $\\nu$ = {r['nu']:.2f}" if np.isfinite(r["nu"]) else "")
            ax.plot(r["strain"], r["stress"], color=c, label=lab)
            ax.fill_between(r["strain"], r["stress"] - np.nan_to_num(r["sem"]), r["stress"] + np.nan_to_num(r["sem"]),
                            color=c, alpha=0.25, lw=0)
            if np.isfinite(r["eps_Y"]):
                ax.plot(r["eps_Y"], r["sigma_Y"], "o", mfc="none", color=c, ms=8)
            ok = (r["strain"] > 0) & (r["stress"] > 0)
            ins.loglog(r["strain"][ok], r["stress"][ok], color=c, lw=0.8)
        ins.tick_params(labelsize=6)
        ins.set_xlabel("$\\epsilon$", fontsize=7)
        ins.set_ylabel("$\\sigma$", fontsize=7)
        ax.set(xlabel="strain $\\epsilon$", ylabel="shear stress $\\sigma$ (units $k_v/D^2$)",
               title=f"({'AB'[j] if j < 2 else j}) 2D, $P_0$ = {p0:g}, N = {p['n']}")
        ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    f = out / "figS16_2d.png"
    fig.savefig(f, dpi=120)
    plt.close(fig)
    return [f]


if __name__ == "__main__":
    from granshear.workflow import run_scene

    sys.exit(run_scene(main))
