"""Quickstart: the README's main job — one small sample through the whole pipeline.

swap MC at phi_g (hard spheres) -> compression quench to jamming (phi_j) and P0 -> AQS shear
under Lees–Edwards boundaries -> fit sigma ~ eps^nu and the yield point -> comparison with the
EFT breaking point at that nu -> results printed, stored in HDF5 (with provenance), and plotted.

Presets: ``small`` (default; N = 128, 3D, a few minutes on one core) and ``paper`` (N = 8000,
the paper's steps; the printed estimate says why it belongs on a cluster). Override any
parameter with --set KEY=VALUE (TOML syntax) or --config FILE.toml; they are stored with the
results. Killed and restarted with the same --out, finished stages are reused and AQS resumes.

    python workflows/quickstart.py                    # writes runs/quickstart/
    python workflows/quickstart.py --set seed=3 --out runs/qs3
"""
from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

PRESETS = {
    # NOTE: one sample is noisy (single curves have stress drops); the ensemble scenes average.
    "small": dict(n=128, d=3, phi_g=0.60, sweeps=3000, p0=1e-2, max_strain=0.25, step=1e-3, seed=0, dphi0=1e-4,
                  dphi_min=1e-6, dphi_p=1e-5, tol=1e-11, poisson=0.97),
    "paper": dict(n=8000, d=3, phi_g=0.643, sweeps=100000, p0=1e-2, max_strain=0.5, step=1e-4, seed=0, dphi0=1e-4,
                  dphi_min=1e-6, dphi_p=1e-5, tol=1e-11, poisson=0.97),
}


def estimate_core_seconds(p: dict) -> float:
    """`granshear.pipeline.estimate_sample_seconds` (a cost model fitted to runs made here)."""
    from granshear.pipeline import estimate_sample_seconds

    keys = ("n", "d", "phi_g", "sweeps", "p0", "max_strain", "step", "seed", "dphi0", "dphi_min", "dphi_p", "tol")
    return estimate_sample_seconds({k: p[k] for k in keys})


def main(argv=None):
    from granshear.workflow import prepare_out, resolve_params, scene_parser

    ap = scene_parser(__doc__, PRESETS, "runs/quickstart")
    p, args = resolve_params(ap, PRESETS, argv)
    est = estimate_core_seconds(p)
    print(f"granshear quickstart, preset '{p['preset']}': {p}")
    print(f"estimated cost: ~{est / 60:.1f} core-minutes ({est / 3600:.2g} core-hours)")
    if args.estimate_only:
        return 0
    out = prepare_out(args.out, p)
    from granshear.analysis.curves import fit_nonlinear_exponent
    from granshear.analysis.yielding import breaking_points, yield_point
    from granshear.pipeline import sample_task
    from granshear.store import Store

    t0 = time.perf_counter()
    task = {k: p[k] for k in ("n", "d", "phi_g", "sweeps", "p0", "max_strain", "step", "seed", "dphi0", "dphi_min",
                              "dphi_p", "tol")}
    summary = sample_task(dict(task, key="sample"), out / "quickstart.h5")
    st = Store(out / "quickstart.h5", create=False)
    lg = st.read_log("shear")
    eps, sig = lg["strain"], lg["stress"]
    res = dict(summary)
    try:
        fit = fit_nonlinear_exponent(eps, sig, eps_min=1e-2, x=0.9)
        res.update(nu=fit.nu, nu_err=fit.nu_err)
    except ValueError as exc:
        res.update(nu=math.nan, nu_err=math.nan, nu_message=str(exc))
    try:
        yp = yield_point(eps, sig, c=0.98, n_boot=0)
        res.update(eps_Y=yp.eps_Y, sigma_Y=yp.sigma_Y)
    except ValueError as exc:
        res.update(eps_Y=math.nan, sigma_Y=math.nan, yield_message=str(exc))
    # a single curve yields by a sharp drop; its largest drop is the single-sample breaking point (SM S10)
    try:
        bp1 = breaking_points([(eps, sig)])
        res.update(eps_b=float(bp1.eps_b[0]), sigma_b=float(bp1.sigma_b[0]))
    except ValueError as exc:  # e.g. a curve without any stress drop (short max_strain)
        res.update(eps_b=math.nan, sigma_b=math.nan, breaking_message=str(exc))
    theory = None
    if np.isfinite(res["nu"]) and res["nu"] > 0:
        from theory.eft import PowerLawEFT

        try:
            m = PowerLawEFT.from_observables(res["nu"], p["poisson"])
            bp = m.breaking_point()
            an = m.breaking_point("anisotropic")
            theory = dict(eft_eps_Y_isotropic=bp.eps_Y, eft_eps_Y_full_spectrum=an.eps_Y, eft_poisson=p["poisson"])
        except ValueError as exc:
            theory = dict(eft_message=str(exc))
    res["theory"] = theory
    res["wall_time_total"] = time.perf_counter() - t0
    (out / "summary.json").write_text(json.dumps(res, indent=1, default=float))
    print(f"done in {res['wall_time_total']:.0f} s")
    for k, v in res.items():
        print(f"  {k:24s} {v}")
    png = plot(st, res, out)
    print(f"stored: {out / 'quickstart.h5'}; figure: {png}; summary: {out / 'summary.json'}")
    return 0


def plot(st, res, out: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    q = st.read_log("quench")
    qa = st.run_attrs("quench")["result"]
    sh = st.read_log("shear")
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.3))
    k = np.arange(len(q["phi"]))
    jam = q["jammed"].astype(bool)
    ax[0].plot(k[~jam], q["phi"][~jam], ".", ms=3, color="C0", label="unjammed")
    ax[0].plot(k[jam], q["phi"][jam], ".", ms=3, color="C3", label="jammed")
    ax[0].axhline(qa["phi_j"], color="k", ls=":", label=f"$\\varphi_j$ = {qa['phi_j']:.5f}")
    ax[0].set(xlabel="minimisation", ylabel="$\\varphi$", title=f"quench from swap MC ($\\varphi_g$ = {res['phi_g']})")
    ax[0].legend(fontsize=8)
    eps, sig = sh["strain"], sh["stress"]
    ax[1].plot(eps, sig, "-", lw=1)
    if np.isfinite(res.get("eps_Y", np.nan)):
        ax[1].plot(res["eps_Y"], res["sigma_Y"], "o", mfc="none", ms=9, color="C3", label="yield (c = 0.98)")
    if np.isfinite(res.get("eps_b", np.nan)):
        ax[1].plot(res["eps_b"], res["sigma_b"], "v", ms=8, color="C1", label="largest stress drop (breaking point)")
    ax[1].set(xlabel="strain $\\epsilon$", ylabel="$\\sigma$ ($k_v/D^3$)",
              title=f"AQS, $P_0$ = {res['p0']:g}, N = {res['n']}")
    if ax[1].get_legend_handles_labels()[0]:
        ax[1].legend(fontsize=8)
    sel = (eps >= 1e-2) & (sig > 0)
    ax[2].loglog(eps[sel], sig[sel], ".", ms=3, label="simulation")
    if np.isfinite(res.get("nu", np.nan)):
        x = eps[sel]
        a = np.exp(np.median(np.log(sig[sel]) - res["nu"] * np.log(x)))
        ax[2].loglog(x, a * x ** res["nu"], "k--", lw=0.8, label=f"$\\nu$ = {res['nu']:.2f} ± {res['nu_err']:.2f}")
    th = res.get("theory") or {}
    if "eft_eps_Y_isotropic" in th:
        ax[2].text(0.03, 0.05, f"EFT at this $\\nu$ (Poisson ratio {th['eft_poisson']}): $\\epsilon_Y$ = "
                   f"{th['eft_eps_Y_isotropic']:.2f} (isotropic), {th['eft_eps_Y_full_spectrum']:.2f} (full spectrum)\n"
                   "(the paper compares trends with nu, not values)", transform=ax[2].transAxes, fontsize=7)
    ax[2].set(xlabel="$\\epsilon$", ylabel="$\\sigma$", title="non-linear elasticity $\\sigma \\sim \\epsilon^\\nu$")
    ax[2].legend(fontsize=8)
    fig.tight_layout()
    png = out / "quickstart.png"
    fig.savefig(png, dpi=120)
    plt.close(fig)
    return png


if __name__ == "__main__":
    sys.exit(main())
