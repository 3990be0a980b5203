"""Charts and the markdown table of the AQS fidelity atlas (`aqs_fidelity_report`)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

import bench_aqs_fidelity as B

LABELS = {"curve": r"$\bar\sigma(\epsilon)$: distance / SE", "pressure": r"$P(\epsilon)$: distance / SE",
          "nu": r"$|\Delta\nu|$ / SE", "eps_peak": r"$|\Delta\epsilon_{peak}|$ / SE",
          "sigma_peak": r"$|\Delta\sigma_{peak}|$ / SE", "eps_b": r"$|\Delta\epsilon_b|$ / SE",
          "unjam": r"$|\Delta\epsilon_{unjam}|$ / SE"}


def short(r) -> str:
    """The variant as the tables name it: step (or the adaptive range), then what differs from
    the paper's FIRE at tol 1e-11 (tolerance, minimiser, early stop of unjammed states)."""
    s = f"{r['step']:g}" if r["controller"] == "fixed" else f"adaptive {r['step']:g}-{r['max_step']:g}"
    if r["tol"] != 1e-11:
        s += f" tol {r['tol']:g}"
    if r["minimizer"] != "fire":
        s += f" {r['minimizer']}"
    # (a variant of VARIANTS has "halt"; a result row names the early stop in its variant only)
    halt = r.get("halt") or str(r.get("variant") or r.get("name") or "").partition("_h")[2]
    if halt:
        s += f" halt E/N < {float(halt):g}"
    return s


def _err_over_se(r, obs):
    if obs == "curve":
        return r.get("curve_error_over_sem", math.nan)
    if obs == "pressure":
        return r.get("pressure_error_over_sem", math.nan)
    if obs == "unjam":
        a, b = r.get("unjam_strain_median", math.nan), r.get("ref_unjam_strain_median", math.nan)
        e = math.hypot(r.get("ref_unjam_strain_sem", math.nan), r.get("unjam_strain_sem", math.nan))
    else:
        a, b = r.get(obs, math.nan), r.get(f"ref_{obs}", math.nan)
        e = math.hypot(r.get(f"ref_{obs}_err", math.nan), r.get(f"{obs}_err", math.nan))
    try:
        d = abs(float(a) - float(b))
    except (TypeError, ValueError):
        return math.nan
    if not (math.isfinite(d) and math.isfinite(e)):
        return math.nan
    return d / e if e > 0 else (0.0 if d == 0 else math.inf)


def plot_all(rows, curves_all, where: Path, prefix: str = "aqs_fidelity"):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in rows if "seconds_per_strain" in r]
    p0s = sorted({r["p0"] for r in rows})
    obs = ["curve", "pressure", "nu", "eps_peak", "sigma_peak", "eps_b", "unjam"]
    fig, axes = plt.subplots(len(obs), max(len(p0s), 1), figsize=(6 * max(len(p0s), 1), 2.6 * len(obs)),
                             squeeze=False)
    for j, p0 in enumerate(p0s):
        for i, o in enumerate(obs):
            ax = axes[i][j]
            rs = [r for r in rows if r["p0"] == p0]
            pgs = sorted({r["phi_g"] for r in rs})
            anyv = False
            for k, pg in enumerate(pgs):
                for r in (x for x in rs if x["phi_g"] == pg):
                    y = _err_over_se(r, o)
                    if not np.isfinite(y):
                        continue
                    anyv = True
                    y = max(y, 1e-3)
                    mk = "o" if r["minimizer"] == "fire" and r["tol"] == 1e-11 else ("s" if r["minimizer"] == "cg"
                                                                                     else "^")
                    ax.plot(r["seconds_per_strain"], y, mk, color=f"C{k}", mfc="none" if not r["complete"] else None)
                    ax.annotate(short(r), (r["seconds_per_strain"], y), fontsize=6, xytext=(2, 2),
                                textcoords="offset points")
            ax.axhline(1.0, color="k", lw=0.6, ls="--")
            ax.set(xscale="log", yscale="log", ylabel=LABELS[o])
            if i == 0:
                ax.set_title(f"P0 = {p0:g}, N = {rs[0]['n'] if rs else ''} (colours: phi_g {', '.join(map(str, pgs))};"
                             " o fire, ^ tol, s cg; open: range incomplete)", fontsize=7)
            if i == len(obs) - 1:
                ax.set_xlabel("wall seconds per unit strain (one loaded core)")
            if not anyv:
                ax.text(0.5, 0.5, "not defined in the range reached", transform=ax.transAxes, ha="center", fontsize=8)
    fig.tight_layout()
    f1 = where / f"{prefix}_cost_error.png"
    fig.savefig(f1, dpi=110)
    plt.close(fig)

    keys = sorted(curves_all)
    figs = [f1]
    for what, fname in (("stress", f"{prefix}_curves.png"), ("pressure", f"{prefix}_pressure.png")):
        fig, axes = plt.subplots(max(len(p0s), 1), 2, figsize=(12, 4.2 * max(len(p0s), 1)), squeeze=False)
        for (p0, pg) in keys:
            i = p0s.index(p0) if p0 in p0s else 0
            j = sorted({k[1] for k in keys}).index(pg) % 2
            ax = axes[i][j]
            data = curves_all[(p0, pg)]
            rr = [r for r in rows if r["p0"] == p0 and r["phi_g"] == pg]
            e_hi = max([r["strain_range"] for r in rr if np.isfinite(r.get("strain_range", math.nan))] or [math.nan])
            if not np.isfinite(e_hi):
                continue
            steps = sorted({v["step"] for v in B.VARIANTS})
            for v in B.active_variants(verbose=False):
                by = data.get(v["name"])
                if not by:
                    continue
                grid = by[min(by)]["strain"]
                grid = grid[grid <= e_hi + 1e-12]
                import aqs_fidelity_metrics as M

                Y = M.ensemble_on_grid([(c["strain"], c[what]) for c in by.values()], grid)
                m = np.nanmean(Y, axis=0)
                if v["name"] == B.REFERENCE:
                    s = np.nanstd(Y, axis=0, ddof=1) / np.sqrt(Y.shape[0])
                    ax.fill_between(grid, m - s, m + s, color="k", alpha=0.2, lw=0)
                    ax.plot(grid, m, color="k", lw=1.2, label=f"reference (1e-4, n = {Y.shape[0]}) ± SEM")
                    continue
                c = matplotlib.cm.viridis(steps.index(v["step"]) / max(len(steps) - 1, 1))
                ls = "-" if v["tol"] == 1e-11 and v["minimizer"] == "fire" else (":" if v["minimizer"] == "cg" else "--")
                ax.plot(grid, m, color=c, ls=ls, lw=0.9, label=short(dict(v, max_step=v.get("max_step", 0))))
            ax.set(xlabel="strain $\\epsilon$", ylabel="$\\bar\\sigma$" if what == "stress" else "$\\bar P$",
                   title=f"P0 = {p0:g}, $\\varphi_g$ = {pg:g}")
            if what == "pressure" and p0 < 1:
                ax.set_yscale("symlog", linthresh=1e-6)
            ax.legend(fontsize=6, ncol=2)
        fig.tight_layout()
        f = where / fname
        fig.savefig(f, dpi=110)
        plt.close(fig)
        figs.append(f)
    return figs


def _fmt(x, err=None, digits=3):
    try:
        x = float(x)
    except (TypeError, ValueError):
        return "—"
    if not math.isfinite(x):
        return "—"
    s = f"{x:.{digits}g}"
    if err is not None:
        try:
            e = float(err)
            if math.isfinite(e):
                s += f" ± {e:.2g}"
        except (TypeError, ValueError):
            pass
    return s


def _div(r):
    if r["is_reference"]:
        return "—"
    if not r.get("n_diverged"):
        return f"never (0/{r['samples']})"
    return f"{_fmt(r['divergence_strain_median'])} ({r['n_diverged']}/{r['samples']})"


def _peak(r):
    if not np.isfinite(r.get("eps_peak", math.nan)):
        return "— (no peak in range)"
    return f"{_fmt(r['eps_peak'], r['eps_peak_err'])} ({r['peak_method']})"


def _mark(r, o):
    v = r.get("within_1se", {}).get(o)
    return "" if v is None else (" ✓" if v else " ✗")


def markdown_table(rows, rec, cost1000=None) -> str:
    out = ["| P0 | φg | variant | range ε ≤ | complete | samples | s / unit strain (ratio to ref) | minimisations / strain "
           "| FIRE/CG iterations / strain | paths part at ε (median, samples) | curve dist./SE (rel. diff.) | P(ε) dist./SE | ν | ε_peak (method) | σ_peak | ε_b "
           "| unjam ε (median) | re-jam ε (median) |",
           "|" + "---|" * 18]
    for r in sorted(rows, key=lambda r: (r["p0"], r["phi_g"], r["group"] != "main", r["step"], r["tol"],
                                         r["minimizer"])):
        if "seconds_per_strain" not in r:
            name = short(r) if all(k in r for k in ("step", "tol", "minimizer", "controller")) else r["variant"]
            out.append(f"| {r['p0']:g} | {r['phi_g']:g} | {name} | — | no | {r['samples']} | "
                       + " | ".join(["—"] * 12) + " |")
            continue
        unj = "—" if r["p0"] >= 1 else (_fmt(r["unjam_strain_median"]) + f" ({r['n_unjammed']}/{r['samples']})"
                                        + _mark(r, "unjam"))
        out.append(
            f"| {r['p0']:g} | {r['phi_g']:g} | {short(r)}{' (ref)' if r['is_reference'] else ''} | "
            f"{r['strain_range']:g} | {'yes' if r['complete'] else 'no'} | {r['samples']} | "
            f"{_fmt(r['seconds_per_strain'])} ({_fmt(r['cost_ratio_seconds'], digits=2)}) | "
            f"{_fmt(r['minimizations_per_strain'])} | {_fmt(r['iterations_per_strain'])} | "
            f"{_div(r)} | "
            f"{_fmt(r['curve_error_over_sem'], digits=2)}{_mark(r, 'curve')} ({_fmt(r.get('curve_rel_diff'), digits=2)}) | "
            f"{_fmt(r['pressure_error_over_sem'], digits=2)}{_mark(r, 'pressure')} | "
            f"{_fmt(r['nu'], r['nu_err'])}{_mark(r, 'nu')} | "
            f"{_peak(r)}{_mark(r, 'eps_peak')} | "
            f"{_fmt(r['sigma_peak'], r['sigma_peak_err'])}{_mark(r, 'sigma_peak')} | "
            f"{_fmt(r['eps_b'], r['eps_b_err'])}{_mark(r, 'eps_b')} | {unj} | "
            f"{_fmt(r.get('rejam_strain_median')) if r['p0'] < 1 else '—'} |")
    out += ["", "Cheapest variant within one standard error of the reference at every φg (✓ above), by wall "
            "seconds per unit strain relative to the reference on the same range (force evaluations relative to the "
            "reference in brackets):", "", "| P0 | observable | variant | wall time / reference (force evaluations) | on ε ≤ | "
            "also within 1 SE |", "|---|---|---|---|---|---|"]
    for x in rec:
        if x["variant"] is None:
            out.append(f"| {x['p0']:g} | {x['observable']} | — ({x['note']}) | | | |")
        else:
            at = "" if len(x["phi_g"]) > 1 else f" (defined at φg = {x['phi_g'][0]:g} only)"
            out.append(f"| {x['p0']:g} | {x['observable']}{at} | {x['variant']} | {x['cost_ratio_seconds']:.2g} "
                       f"({x['cost_ratio_evaluations']:.2g}) | {x['strain_range']:g} | "
                       f"{', '.join(v for v in x['passing'] if v != x['variant'])} |")
    if cost1000:
        out += ["", "Cost at N = 1000 (one state: the random-start quenched packing at P0 = 1e-2 of the minimiser "
                "benchmark, runs/minimisers_cache; ε from 0 to the range shown, at least one step; wall time on the "
                "loaded machine):", "",
                "| P0 | variant | range | s / minimisation | s / unit strain (ratio) | minimisations / strain | "
                "force evaluations / strain (ratio) | P at the end |", "|---|---|---|---|---|---|---|---|"]
        for r in cost1000:
            out.append(f"| {r['p0']:g} | {r['variant']} | {r['strain']:g} | {_fmt(r.get('seconds_per_step'))} | "
                       f"{_fmt(r.get('seconds_per_strain'))} ({_fmt(r.get('cost_ratio_seconds'), digits=2)}) | "
                       f"{_fmt(r.get('minimizations_per_strain'))} | {_fmt(r.get('evaluations_per_strain'))} "
                       f"({_fmt(r.get('cost_ratio_evaluations'), digits=2)}) | {_fmt(r.get('pressure_end'))} |")
    return "\n".join(out) + "\n"
