"""Benchmark (issue 14): minimisers near jamming, side by side from the same starts.

Sections:
  aqs     a chain of consecutive AQS steps (delta eps = 1e-4, affine step then minimisation) on a
          quenched 3D packing; at every step the SAME affinely strained state is minimised by the
          paper's FIRE (``minimizer="fire"``) and by each other method; the chain follows FIRE.
          Per step: force evaluations, iterations, wall time, and whether the minimum is the same
          as FIRE's (non-rattler positions to 1e-8 after removing the mean translation, the same
          non-rattler contact network, sigma and P to 1e-9 relative), with what differs.
  quench  the paper's compression quench (granshear.quench) with each method from the same
          random packing: wall time, iterations, phi_j and P reached.
Start packings: random 3D packings (phi = 0.62) quenched with FIRE to P0 and cached in
runs/minimiser_cache/ (benchmarks/make_minimiser_packings.py). Writes
benchmarks/results/bench_minimisers.json (merged per case) and .png.

Usage: python benchmarks/bench_minimisers.py aqs --n 256 --p0 1e-2 --steps 20
       python benchmarks/bench_minimisers.py quench --n 256 --p0 1e-2
       python benchmarks/bench_minimisers.py plot
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from make_minimiser_packings import make  # noqa: E402

from granshear.contacts import find_contacts, rattlers  # noqa: E402
from granshear.lammps_runtime import LammpsSession, NotConvergedError  # noqa: E402
from granshear.minimizers import relax, resolve_minimizer  # noqa: E402
from granshear.packing import Packing, random_packing  # noqa: E402

OUT = Path(__file__).resolve().parent / "results" / "bench_minimisers.json"
METHODS = {
    "fire": dict(minimizer="fire"),
    "newton": dict(minimizer="newton"),
    "fire tol 1e-12": dict(minimizer="fire", tol=1e-12),   # FIRE's own precision at the paper's tol
    "newton (switch 1e-8)": dict(minimizer="newton", newton_switch=1e-8),
    "plbfgs": dict(minimizer="plbfgs"),
    # the first version's settings (SuperLU, memory 100) beside today's defaults (CHOLMOD, memory 50)
    "plbfgs superlu m100": dict(minimizer="plbfgs", plbfgs_solver="superlu", plbfgs_memory=100),
    "plbfgs fire-first 5000": dict(minimizer="plbfgs", plbfgs_fire_first=5000),
    # FIRE's own choice of basin: the paper's FIRE with a smaller largest step (tmax 1 against 2)
    "fire tmax 1": dict(minimizer="fire", tmax=1.0),
}


def load(n, p0, seed=0):
    z = np.load(make(n, p0, seed))
    return Packing(positions=z["positions"], diameters=z["diameters"], box=z["box"], tilt=z["tilt"], d=int(z["d"]))


def affine_step(s: LammpsSession, de: float):
    L, t = s.box()
    s.command(f"change_box all xy final {float(t[0] + de * L[1])!r} remap units box")
    s.command("run 0 post no")


def compare(pa: Packing, pb: Packing, oa: dict, ob: dict):
    """What differs between two minima of the same start (a = FIRE)."""
    ca, cb = find_contacts(pa), find_contacts(pb)
    ra, rb = rattlers(ca, pa.d), rattlers(cb, pb.d)
    nr = ~ra & ~rb
    dx = pa.minimum_image(pb.positions - pa.positions)
    dx -= dx[nr].mean(0) if nr.any() else 0.0
    dxmax = float(np.max(np.linalg.norm(dx[nr], axis=1))) if nr.any() else 0.0

    def net(c, r):
        keep = ~r[c.pairs[:, 0]] & ~r[c.pairs[:, 1]] if len(c.pairs) else np.zeros(0, bool)
        return {(int(i), int(j)) for i, j in c.pairs[keep]}

    na, nb = net(ca, ra), net(cb, rb)
    dsig = abs(ob["shear_stress"] - oa["shear_stress"]) / max(abs(oa["shear_stress"]), 1e-300)
    dP = abs(ob["pressure"] - oa["pressure"]) / max(abs(oa["pressure"]), 1e-300)
    row = dict(dx_max=dxmax, contacts_only_fire=len(na - nb), contacts_only_other=len(nb - na),
               rattlers_fire=int(ra.sum()), rattlers_other=int(rb.sum()), dsigma_rel=float(dsig), dP_rel=float(dP),
               unjammed_fire=bool(oa["energy_per_particle"] < 1e-13),
               unjammed_other=bool(ob["energy_per_particle"] < 1e-13))
    row["dsigma_over_P"] = float(abs(ob["shear_stress"] - oa["shear_stress"]) / max(abs(oa["pressure"]), 1e-300))
    row["same"] = bool(dxmax < 1e-8 and na == nb and dsig < 1e-9 and dP < 1e-9)
    # NOTE: FIRE's own precision at tol = 1e-11 ("fire tol 1e-12" vs "fire") is ~1e-9 in P and
    # ~1e-7 in sigma/|sigma| (sigma << P): "same_p" measures sigma on the scale of P instead
    row["same_p"] = bool(dxmax < 1e-8 and na == nb and row["dsigma_over_P"] < 1e-8 and dP < 1e-8)
    row["same_loose"] = bool(dxmax < 1e-6 and na == nb and dsig < 1e-6 and dP < 1e-6)
    return row


def sec_aqs(args):
    pk = load(args.n, args.p0, args.seed)
    methods = {k: resolve_minimizer(v["minimizer"], **{a: b for a, b in v.items() if a != "minimizer"})
               for k, v in METHODS.items() if k in args.methods}
    rows = {k: [] for k in methods}
    with LammpsSession(pk) as s:
        relax(s, methods["fire"])
        for step in range(1, args.steps + 1):
            affine_step(s, args.step)
            x_aff = s.positions()
            res = {}
            for name, p in methods.items():
                s.set_positions(x_aff)
                t0 = time.perf_counter()
                try:
                    r = relax(s, p)
                except NotConvergedError as exc:   # recorded, never silently accepted
                    r = exc.result
                    r.message = f"NOT CONVERGED: {exc}"
                wall = time.perf_counter() - t0
                res[name] = (s.packing(), s.observables(), r, wall)
            pa, oa, _, _ = res["fire"]
            for name, (pb, ob, r, wall) in res.items():
                row = dict(step=step, evaluations=int(r.evaluations), iterations=int(r.iterations), wall=wall,
                           message=r.message, stop=r.stop_reason, mean_force=float(r.mean_force),
                           sigma=float(ob["shear_stress"]), P=float(ob["pressure"]),
                           epa=float(ob["energy_per_particle"]))
                if name != "fire":
                    row.update(compare(pa, pb, oa, ob))
                rows[name].append(row)
            line = " | ".join(f"{k}: {rows[k][-1]['evaluations']:6d} ev {rows[k][-1]['wall']:6.2f} s"
                              + ("" if k == "fire" else f" dx {rows[k][-1]['dx_max']:.0e} "
                                 f"{'same' if rows[k][-1]['same'] else 'DIFF'} ({rows[k][-1]['stop']})")
                              for k in rows)
            print(f"step {step:3d} sigma {oa['shear_stress']: .3e} P {oa['pressure']:.3e}  {line}", flush=True)
            s.set_positions(pa.positions)   # the chain follows the paper's FIRE
    summ = {}
    for name, rr in rows.items():
        ev = np.array([r["evaluations"] for r in rr])
        wl = np.array([r["wall"] for r in rr])
        summ[name] = dict(evaluations_mean=float(ev.mean()), evaluations_median=float(np.median(ev)),
                          wall_mean=float(wl.mean()), steps=len(rr))
        if name != "fire":
            jam = [not r["unjammed_fire"] for r in rr]
            summ[name].update(frac_same=float(np.mean([r["same"] for r in rr])),
                              frac_same_p=float(np.mean([r["same_p"] for r in rr])),
                              frac_same_p_jammed=float(np.mean([r["same_p"] for r, j in zip(rr, jam) if j]))
                              if any(jam) else float("nan"),
                              steps_jammed=int(np.sum(jam)),
                              frac_same_network=float(np.mean([r["contacts_only_fire"] == r["contacts_only_other"] == 0
                                                               for r in rr])),
                              frac_same_loose=float(np.mean([r["same_loose"] for r in rr])),
                              frac_newton_finished=float(np.mean([r["stop"] in ("newton", "plbfgs") for r in rr])),
                              dx_max_median=float(np.median([r["dx_max"] for r in rr])))
    for name in summ:
        summ[name]["evaluation_ratio_fire_over_this"] = summ["fire"]["evaluations_mean"] / summ[name]["evaluations_mean"]
        summ[name]["wall_ratio_fire_over_this"] = summ["fire"]["wall_mean"] / summ[name]["wall_mean"]
    return dict(n=args.n, p0=args.p0, seed=args.seed, step=args.step, steps=args.steps, summary=summ, rows=rows)


def sec_quench(args):
    from granshear.quench import quench
    out = {}
    for name in args.methods:
        v = METHODS[name]
        t0 = time.perf_counter()
        r = quench(random_packing(args.n, 3, 0.62, seed=args.seed), args.p0,
                   **{("minimizer" if a == "minimizer" else a): b for a, b in v.items()})
        out[name] = dict(wall=time.perf_counter() - t0, iterations=int(r.iterations), phi_j=r.phi_j,
                         pressure=r.pressure, n_minimizations=r.n_minimizations)
        print(name, out[name], flush=True)
    return dict(n=args.n, p0=args.p0, seed=args.seed, results=out)


def merge(key, val):
    data = json.loads(OUT.read_text()) if OUT.exists() else {}
    data[key] = val
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(data, indent=1))


def plot():
    """Per AQS case two panels (force evaluations and wall time per step, every method), cases
    laid out four to a row."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    data = json.loads(OUT.read_text())
    cases = [k for k in data if k.startswith("aqs")]
    ncol = min(4, max(len(cases), 1))
    nrow = -(-max(len(cases), 1) // ncol)
    fig, axes = plt.subplots(2 * nrow, ncol, figsize=(4.4 * ncol, 3.3 * 2 * nrow), squeeze=False)
    for i, k in enumerate(cases):
        c = data[k]
        top, bot = axes[2 * (i // ncol), i % ncol], axes[2 * (i // ncol) + 1, i % ncol]
        for name, rr in c["rows"].items():
            st = [r["step"] for r in rr]
            sm = c["summary"][name]
            top.semilogy(st, [r["evaluations"] for r in rr], "o-", ms=3, label=f"{name}: {sm['evaluations_mean']:.0f}/step")
            bot.semilogy(st, [r["wall"] for r in rr], "o-", ms=3, label=f"{name}: {sm['wall_mean']:.2f} s/step")
        tag = "_".join(x for x in k.split("_")[3:] if not x.startswith("step")) or "first"   # --tag
        top.set_title(f"AQS 3D N={c['n']} P0={c['p0']:g} δε={c.get('step', 1e-4):g} [{tag}]", fontsize=9)
        top.set_ylabel("force evaluations per step")
        bot.set_ylabel("wall per step [s] (loaded)")
        bot.set_xlabel("step")
        for ax in (top, bot):
            ax.legend(fontsize=6)
    for j in range(len(cases), nrow * ncol):
        axes[2 * (j // ncol), j % ncol].set_visible(False)
        axes[2 * (j // ncol) + 1, j % ncol].set_visible(False)
    fig.tight_layout()
    fig.savefig(OUT.with_suffix(".png"), dpi=100)


def table() -> str:
    """Markdown table of every stored AQS case: method, N, P0, evaluations/step, wall/step,
    same minimum (jammed steps), how often Newton finished."""
    data = json.loads(OUT.read_text())
    lines = ["| method | N | P0 | δε | steps (jammed) | evaluations/step mean (median) | wall/step [s] | "
             "FIRE/this evaluations | FIRE/this wall | same minimum, jammed steps | own method finished |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for k, c in data.items():
        if not k.startswith("aqs"):
            continue
        for name, sm in c["summary"].items():
            jam = sm.get("steps_jammed", "")
            same = f"{sm['frac_same_p_jammed']:.0%}" if "frac_same_p_jammed" in sm else "(reference)"
            fin = f"{sm['frac_newton_finished']:.0%}" if name.startswith(("newton", "plbfgs")) else ""
            lines.append(f"| {name} | {c['n']} | {c['p0']:g} | {c.get('step', 1e-4):g} | {sm['steps']} ({jam}) | {sm['evaluations_mean']:.0f} "
                         f"({sm['evaluations_median']:.0f}) | {sm['wall_mean']:.2f} | "
                         f"{sm['evaluation_ratio_fire_over_this']:.1f} | {sm['wall_ratio_fire_over_this']:.2f} | "
                         f"{same} | {fin} |")
    for k, c in data.items():
        if k.startswith("quench"):
            for name, r in c["results"].items():
                lines.append(f"| quench: {name} | {c['n']} | {c['p0']:g} | | {r['n_minimizations']} minimisations | "
                             f"{r['iterations']} iterations in all | {r['wall']:.0f} (total) | | | "
                             f"phi_j {r['phi_j']:.6f}, P {r['pressure']:.4g} | |")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("section", choices=["aqs", "quench", "plot", "table"])
    ap.add_argument("--n", type=int, default=256)
    ap.add_argument("--p0", type=float, default=1e-2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--step", type=float, default=1e-4)
    ap.add_argument("--methods", nargs="*", default=["fire", "newton", "fire tol 1e-12"])
    ap.add_argument("--tag", default="", help="suffix of the case's key in the JSON (keeps earlier cases)")
    a = ap.parse_args()
    if "fire" not in a.methods:
        a.methods = ["fire"] + a.methods
    if a.section == "aqs":
        merge(f"aqs_n{a.n}_p{a.p0:g}" + (f"_step{a.step:g}" if a.step != 1e-4 else "") + (f"_{a.tag}" if a.tag else ""),
              sec_aqs(a))
    elif a.section == "quench":
        merge(f"quench_n{a.n}_p{a.p0:g}" + (f"_{a.tag}" if a.tag else ""), sec_quench(a))
    elif a.section == "table":
        print(table())
        return
    plot()


if __name__ == "__main__":
    main()
