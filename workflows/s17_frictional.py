"""Fig. S17: stress-strain curve of the 2D frictional granular model (SM S8) and its fitted nu.

random bidisperse discs (phi = 0.75) -> quasi-static compression to 0.845 (phi_J recorded) ->
cyclic-shear annealing -> decompression to P0 -> AQS shear; all in one LAMMPS session (the
tangential contact histories are part of the state). Stored in runs/s17_frictional/s17.h5
(run kind "frictional_aqs"), plotted to s17_frictional.png, numbers in s17_frictional.json.

Presets (granshear.frictional.protocols.PRESETS): ``small`` (N = 64, coarse steps, 2 cycles,
P0 = 1e-2, frictionless compression ``mu_prepare = 0`` -- see docs/frictional.md "Shear
hardening at N = 64"; a few minutes per seed on one core) and ``paper`` (N = 4000, 1000
cycles, d_eps = 1e-4: its cost is printed and it only runs with --force). Any protocol field
can be overridden: --set n=128, --set mu_prepare=null (friction during the compression too,
the literal SM S8 protocol). Runs resume: a killed scene started again with the same --out
skips finished stages and samples and continues the AQS from its last checkpoint.

nu is fitted (granshear.analysis.fit_nonlinear_exponent, eps >= --eps-min, sigma < 0.9
sigma_max) to the mean curve (weights 1/sem^2) and to every seed; the per-seed mean +- sem is
the error bar to quote (one curve's fit error ignores the correlation of neighbouring points).

    python workflows/s17_frictional.py --seeds 0 1 2          # the small preset, three seeds
    python workflows/s17_frictional.py --seeds 0 --set cycles=4
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def _parse_set(items):
    out = {}
    for it in items:
        k, _, v = it.partition("=")
        try:
            out[k] = json.loads(v)
        except json.JSONDecodeError:
            out[k] = v
    return out


def fit_nu(strain, stress, eps_min=1e-2, x=0.9, err=None):
    """nu by granshear.analysis.fit_nonlinear_exponent (window eps >= eps_min, sigma < x sigma_max;
    ``err``: standard errors of the mean curve, used as weights)."""
    from granshear.analysis.curves import fit_nonlinear_exponent

    if err is not None and not np.all(np.asarray(err) > 0):
        err = None
    f = fit_nonlinear_exponent(strain, stress, eps_min=eps_min, x=x, stress_err=err)
    return dict(nu=f.nu, nu_err=f.nu_err, prefactor=f.prefactor, window=list(f.eps_window), n_points=f.n_points)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", choices=("small", "paper"), default="small")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a protocol field")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--out", default="runs/s17_frictional")
    ap.add_argument("--eps-min", type=float, default=1e-2, help="start of the nu fit window")
    ap.add_argument("--overwrite", action="store_true")
    ap.add_argument("--force", action="store_true", help="really run the paper preset")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)

    from granshear.frictional.pipeline import prepare_and_shear
    from granshear.frictional.protocols import preset
    from granshear.store import Store

    pr = preset(args.preset, **_parse_set(args.set))
    n_aqs = len(pr.aqs_strains()) - 1
    n_cyc = int(pr.cycles * round(4 * pr.strain_max / pr.anneal_step))
    n_comp = int(round((pr.phi_compress - pr.phi_start) / pr.dphi))
    print(f"s17_frictional, preset '{args.preset}': N = {pr.n}, {n_comp} compression + {n_cyc} cycle + ~{n_aqs} AQS "
          f"relaxations per sample ({len(args.seeds)} samples)")
    print("measured here (small preset, N = 64, dt = 1e-3): 3-6 min per seed on a shared core (docs/frictional.md)")
    if args.preset == "paper" and not args.force:
        print("the paper preset is ~1.8e6 relaxations of 4000 grains per sample (10^4-10^5 CPU hours): "
              "pass --force to run it")
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    store = Store(out / "s17.h5")
    curves, results = [], []
    for seed in args.seeds:
        run = f"frictional_{args.preset}_seed{seed}"
        t = time.perf_counter()
        try:  # a complete run is returned as stored, an interrupted one resumes from its checkpoint
            o = prepare_and_shear(pr, seed=seed, store=store, run=run, overwrite=args.overwrite,
                                  progress=not args.quiet)
        except ValueError as exc:
            if "other parameters" not in str(exc):
                raise
            print(f"seed {seed}: {exc}; pass --overwrite to redo it with this protocol")
            return 2
        log, res = o["log"], o["result"]
        how = ("stored run reused" if time.perf_counter() - t < 1 and not o["resumed_from"] else
               f"resumed from {o['resumed_from']}" if o["resumed_from"] else "computed")
        print(f"seed {seed}: phi_J = {res['phi_J']:.4f}, phi0 = {res['phi0']:.4f}, P0 = {res['pressure0']:.3g}, "
              f"sigma(0) = {log['stress'][0]:.3g}, P(end) = {log['pressure'][-1]:.3g}, {res['md_steps_total']} MD steps, "
              f"{res['wall_time']:.1f} s ({how})")
        curves.append((np.asarray(log["strain"]), np.asarray(log["stress"])))
        results.append(res)

    from granshear.analysis.curves import average_curves

    avg = average_curves(curves) if len(curves) > 1 else None
    eps, sig = (avg.strain, avg.mean) if avg is not None else curves[0]
    err = avg.sem if avg is not None else None
    # NOTE: sigma itself is fitted (as in SM S6), not sigma - sigma(0): at P0 = 1e-2 the annealed
    # packings keep a residual stress |sigma(0)| ~ 1e-3 (measured, N = 64), against sigma ~ 0.02-4
    # inside the fit window of the jammed curves
    try:
        nu = fit_nu(eps[1:], sig[1:], eps_min=args.eps_min, err=None if err is None else err[1:])
    except ValueError as exc:
        nu = dict(nu=float("nan"), error=str(exc))
    per_seed = []
    for e, s_ in curves:
        try:
            per_seed.append(fit_nu(e[1:], s_[1:], eps_min=args.eps_min)["nu"])
        except ValueError:
            per_seed.append(float("nan"))
    ps = np.array(per_seed)
    ok = np.isfinite(ps)
    spread = dict(mean=float(ps[ok].mean()) if ok.any() else float("nan"),
                  sem=float(ps[ok].std(ddof=1) / np.sqrt(ok.sum())) if ok.sum() > 1 else float("nan"),
                  values=per_seed)
    summary = dict(preset=args.preset, protocol=pr.as_dict(), seeds=args.seeds, fit=nu, nu_per_seed=spread,
                   samples=results)
    (out / "s17_frictional.json").write_text(json.dumps(summary, indent=1, default=float))
    print(f"fitted nu (mean curve) = {nu.get('nu', float('nan')):.3f} +- {nu.get('nu_err', float('nan')):.3f} "
          f"(window {nu.get('window')}); per seed: {spread['mean']:.3f} +- {spread['sem']:.3f} "
          f"({', '.join(f'{x:.3f}' for x in per_seed)})")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(9, 3.6))
    for e, s_ in curves:
        ax[0].plot(e, s_, lw=0.8, alpha=0.5)
        ax[1].loglog(e[1:], np.clip(s_[1:], 1e-12, None), lw=0.8, alpha=0.5)
    ax[0].plot(eps, sig, "k", lw=1.5, label="mean" if avg is not None else "sample")
    if np.isfinite(nu.get("nu", np.nan)):
        ee = np.linspace(*nu["window"], 20)
        ax[1].loglog(ee, nu["prefactor"] * ee ** nu["nu"], "r--", label=f"nu = {nu['nu']:.2f}")
        ax[1].legend()
    ax[0].set(xlabel="shear strain eps", ylabel="shear stress sigma", title=f"2D frictional, P0 = {pr.p0:g}")
    ax[1].set(xlabel="eps", ylabel="sigma")
    fig.tight_layout()
    fig.savefig(out / "s17_frictional.png", dpi=120)
    print(f"wrote {out / 's17_frictional.png'}, {out / 's17_frictional.json'}, {out / 's17.h5'}")
    return 0


if __name__ == "__main__":
    from granshear.workflow import run_scene

    sys.exit(run_scene(main))
