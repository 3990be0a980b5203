"""Analysis of the AQS fidelity atlas (`bench_aqs_fidelity.py analyse`): reads what the stores hold
(complete or not), compares every variant with the reference on the strain range both reached
in every sample, and writes benchmarks/results/aqs_fidelity.json (one row per (p0, phi_g,
variant)), the charts, the per-sample curves (docs/data/aqs_fidelity/*.npz) and the table of
docs/aqs_fidelity.md (between its ``<!-- table:begin -->`` / ``<!-- table:end -->`` markers).

Observables go through the project's own analysis (`granshear.analysis.GroupAnalysis`: average
curve, nu in eps >= 1e-2 and sigma < 0.9 sigma_max, the yield point sigma_Y = 0.98 sigma_max of
a degree-8 fit of the peak -- or, where that fit fails, the largest point of the average curve,
as fig3_yielding's eps_peak -- and the single-curve breaking points; errors by bootstrap over
samples), each computed for the variant and for the reference on the same range.
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

import aqs_fidelity_metrics as M
import bench_aqs_fidelity as B
from granshear.analysis.curves import P_UNJAM  # (the unjamming criterion, P < 1e-8)

OBSERVABLES = ("curve", "pressure", "nu", "eps_peak", "sigma_peak", "eps_b", "unjam")
PEAK_WINDOW = (0.02, 0.5)  #: strains where a yield peak is looked for (Fig. 3: 0.05-0.25)
PEAK_FRACTION = 0.8  #: ... and below this fraction of the strain range reached


def _f(x):
    try:
        x = float(x)
    except (TypeError, ValueError):
        return math.nan
    return x


def load_curve(path: Path):
    """The segments seg0, seg1, ... of one (state, variant) store joined into one curve (None if
    nothing is stored yet): strain, stress, pressure, iterations, wall_time (row 0 = the start)."""
    from granshear.store import Store

    if not path.exists():
        return None
    try:
        st = Store(path, create=False)
        runs = sorted((r for r in st.runs() if r.startswith("seg")), key=lambda r: int(r[3:]))
        cols = {k: [] for k in ("strain", "stress", "pressure", "iterations", "wall_time", "trials",
                                "trial_iterations")}
        for k, r in enumerate(runs):
            lg = st.read_log(r)
            if not len(lg.get("strain", [])):
                break
            if "trials" not in lg:  # fixed steps: one minimisation per row
                lg = dict(lg, trials=(np.arange(len(lg["strain"])) > 0).astype(float),
                          trial_iterations=lg["iterations"])
            for c in cols:
                a = np.asarray(lg[c], float)
                cols[c].append(a if k == 0 else a[1:])  # row 0 of seg k repeats the end of seg k-1
            if not st.run_attrs(r).get("complete"):
                break
    except (OSError, KeyError, ValueError) as exc:
        print(f"warning: {path}: {exc}")
        return None
    if not cols["strain"]:
        return None
    out = {c: np.concatenate(v) for c, v in cols.items()}
    if out["strain"].size < 2:
        return None
    side = path.with_suffix(".evals.json")
    info = json.loads(side.read_text()) if side.exists() else {}
    it = sum(x[1] for x in info.get("lammps", []))
    ev = sum(x[2] for x in info.get("lammps", []))
    out["evals_per_iteration"] = ev / it if it else math.nan
    out["failed"] = info.get("failed")
    return out


def _cut(c, e_hi):
    m = c["strain"] <= e_hi + 1e-12
    return {k: (v[m] if isinstance(v, np.ndarray) else v) for k, v in c.items()}


def _uniform(c, step):
    """A non-uniform curve (adaptive controller) on the uniform grid of its smallest step."""
    x = c["strain"]
    if np.allclose(np.diff(x), np.diff(x)[0], rtol=1e-6):
        return c["strain"], c["stress"]
    g = np.arange(x[0], x[-1] + 1e-12, step)
    return g, M.on_grid(x, c["stress"], g)


def group_observables(curves, step):
    from granshear.analysis import GroupAnalysis

    cs = [_uniform(c, step) for c in curves]
    r = dict(nu=math.nan, nu_err=math.nan, eps_peak=math.nan, eps_peak_err=math.nan, sigma_peak=math.nan,
             sigma_peak_err=math.nan, peak_method="none", eps_b=math.nan, eps_b_err=math.nan, messages={})
    try:
        g = GroupAnalysis(eps_min=1e-2, x=0.9, c=0.98, yield_fallback="raw_max").compute(cs)
    except ValueError as exc:
        r["messages"] = {"group": str(exc)}
        return r
    d = g.as_dict()
    r.update(nu=_f(d["nu"]), nu_err=_f(d["nu_err"]), eps_peak=_f(d["eps_Y"]), eps_peak_err=_f(d["eps_Y_err"]),
             sigma_peak=_f(d["sigma_Y"]), sigma_peak_err=_f(d["sigma_Y_err"]), peak_method=d["yield_method"],
             eps_b=_f(d["eps_b"]), eps_b_err=_f(d["eps_b_err"]), messages=g.messages,
             eps_b_each=(g.breaking.eps_b.tolist() if g.breaking is not None else None))
    return r


def _cost(curves, e_hi):
    """Cost per unit strain over (0, e_hi]. Minimisations and iterations include the rejected
    trial steps of the adaptive controller (its ``trials``/``trial_iterations`` columns); its
    wall time (the log holds the accepted trial's) is scaled by trial_iterations/iterations."""
    mins, its, secs = [], [], []
    for c in curves:
        m = (c["strain"] <= e_hi + 1e-12)
        m[0] = False
        mins.append(np.sum(c["trials"][m]) / e_hi)
        its.append(np.sum(c["trial_iterations"][m]) / e_hi)
        acc = np.sum(c["iterations"][m])
        scale = np.sum(c["trial_iterations"][m]) / acc if acc > 0 else 1.0
        secs.append(np.sum(c["wall_time"][m]) * scale / e_hi)
    epi = np.nanmean([c["evals_per_iteration"] for c in curves])
    return dict(minimizations_per_strain=float(np.mean(mins)), iterations_per_strain=float(np.mean(its)),
                evaluations_per_strain=float(np.mean(its) * epi) if np.isfinite(epi) else math.nan,
                seconds_per_strain=float(np.mean(secs)), seconds_per_strain_sem=float(np.std(secs, ddof=1) /
                                                                                     np.sqrt(len(secs)))
                if len(secs) > 1 else math.nan)


def _jam(curves):
    un, re = zip(*(M.jamming_transitions(c["strain"], c["pressure"], P_UNJAM) for c in curves))
    return np.array(un), np.array(re)


def compare(p0, phi_g, data, variants, n, planned):
    """Rows of one (p0, phi_g): every variant against the reference on their common range."""
    ref = data.get(B.REFERENCE, {})
    rows, memo = [], {}
    for v in variants:
        var = data.get(v["name"], {})
        seeds = sorted(set(ref) & set(var))
        base = dict(p0=p0, phi_g=phi_g, n=n, samples=len(seeds), step=v["step"], tol=v["tol"],
                    minimizer=v["minimizer"], controller=v["controller"], max_step=v.get("max_step", math.nan),
                    variant=v["name"], group=v["group"], is_reference=v["name"] == B.REFERENCE)
        failed = [var[s]["failed"] for s in var if var[s].get("failed")]
        if len(seeds) < 2:
            rows.append(dict(base, strain_range=math.nan, complete=False, failed=failed or None,
                             note="fewer than 2 samples stored"))
            continue
        e_hi = min(min(ref[s]["strain"][-1], var[s]["strain"][-1]) for s in seeds)
        e_hi = float(np.round(e_hi / 1e-4) * 1e-4)
        R = [_cut(ref[s], e_hi) for s in seeds]
        V = [_cut(var[s], e_hi) for s in seeds]
        key = (e_hi, tuple(seeds))
        if key not in memo:
            memo[key] = group_observables(R, 1e-4)
        gr = memo[key]
        gv = gr if v["name"] == B.REFERENCE else group_observables(V, v["step"])
        grid = R[0]["strain"]
        cd = M.curve_distance_over_sem([(c["strain"], c["stress"]) for c in R],
                                       [(c["strain"], c["stress"]) for c in V], grid)
        pd = M.curve_distance_over_sem([(c["strain"], c["pressure"]) for c in R],
                                       [(c["strain"], c["pressure"]) for c in V], grid)
        cost = _cost(V, e_hi)
        cost_ref = _cost(R, e_hi)
        row = dict(base, strain_range=e_hi, complete=bool(e_hi >= planned[v["group"]] - 1e-9), failed=failed or None,
                   **cost, cost_ratio_seconds=cost["seconds_per_strain"] / cost_ref["seconds_per_strain"],
                   cost_ratio_iterations=cost["iterations_per_strain"] / cost_ref["iterations_per_strain"],
                   cost_ratio_evaluations=cost["evaluations_per_strain"] / cost_ref["evaluations_per_strain"],
                   curve_error_over_sem=cd["total"], pressure_error_over_sem=pd["total"],
                   curve_rel_diff=cd["rel_diff"], pressure_rel_diff=pd["rel_diff"],
                   curve_error_windows=[dict(lo=w["lo"], hi=w["hi"], distance=w["distance"]) for w in cd["windows"]],
                   pressure_error_windows=[dict(lo=w["lo"], hi=w["hi"], distance=w["distance"])
                                           for w in pd["windows"]])
        for k in ("nu", "nu_err", "eps_peak", "eps_peak_err", "sigma_peak", "sigma_peak_err", "eps_b", "eps_b_err",
                  "peak_method"):
            row[k] = gv[k]
            row[f"ref_{k}"] = gr[k]
        # NOTE: a yield peak is only taken as one where the reference's lies in PEAK_WINDOW and
        # below PEAK_FRACTION of the range reached: on a short range the largest point of the
        # average curve is a pre-drop point of the elastic-plastic noise, not the yield peak
        ep = gr["eps_peak"]
        if not (np.isfinite(ep) and PEAK_WINDOW[0] <= ep <= min(PEAK_WINDOW[1], PEAK_FRACTION * e_hi)):
            for k in ("eps_peak", "eps_peak_err", "sigma_peak", "sigma_peak_err"):
                row[k] = row[f"ref_{k}"] = math.nan
            row["peak_method"] = f"no peak inside the range (reference's max at {ep:.3g})"
        row["messages"] = {k: str(m)[:200] for k, m in gv["messages"].items()}
        if gv.get("eps_b_each") and gr.get("eps_b_each"):
            tolb = max(v["step"], 1e-4) * 1.01
            row["eps_b_match_fraction"] = float(np.mean(np.abs(np.array(gv["eps_b_each"]) -
                                                               np.array(gr["eps_b_each"])) <= tolb))
        if p0 < 1:
            uv, rv = _jam(V)
            ur, rr = _jam(R)
            row.update(unjam_strain_median=float(np.nanmedian(uv)) if np.isfinite(uv).any() else math.nan,
                       unjam_strain_sem=float(np.nanstd(uv, ddof=1) / np.sqrt(np.isfinite(uv).sum()))
                       if np.isfinite(uv).sum() > 1 else math.nan,
                       n_unjammed=int(np.isfinite(uv).sum()),
                       rejam_strain_median=float(np.nanmedian(rv)) if np.isfinite(rv).any() else math.nan,
                       n_rejammed=int(np.isfinite(rv).sum()),
                       ref_unjam_strain_median=float(np.nanmedian(ur)) if np.isfinite(ur).any() else math.nan,
                       ref_unjam_strain_sem=float(np.nanstd(ur, ddof=1) / np.sqrt(np.isfinite(ur).sum()))
                       if np.isfinite(ur).sum() > 1 else math.nan,
                       ref_rejam_strain_median=float(np.nanmedian(rr)) if np.isfinite(rr).any() else math.nan,
                       unjam_strain_paired_max_abs_diff=float(np.nanmax(np.abs(uv - ur)))
                       if np.isfinite(uv - ur).any() else math.nan)
        else:
            row.update(unjam_strain_median=math.nan, rejam_strain_median=math.nan, n_unjammed=0)
        # NOTE: rtol 1e-3 of max|sigma_ref|: a looser tolerance moves sigma by ~1e-6 relative on
        # the same minimum; another minimum (a plastic event taken differently) by far more
        div = np.array([M.divergence_strain((r["strain"], r["stress"]), (w["strain"], w["stress"]), rtol=1e-3)
                        for r, w in zip(R, V)])
        row.update(divergence_strain_median=float(np.nanmedian(div)) if np.isfinite(div).any() else math.nan,
                   n_diverged=int(np.isfinite(div).sum()),
                   divergence_strain_each=[None if not np.isfinite(x) else float(x) for x in div])
        row["within_1se"] = verdicts(row)
        rows.append(row)
    return rows


def verdicts(row) -> dict:
    """Per observable: True/False/None (undefined) -- is the variant within one standard error of
    the reference (combined errors; curves: distance <= 1)?"""
    out = dict(curve=(row["curve_error_over_sem"] <= 1.0) if np.isfinite(row["curve_error_over_sem"]) else None,
               pressure=(row["pressure_error_over_sem"] <= 1.0) if np.isfinite(row["pressure_error_over_sem"])
               else None)
    for k in ("nu", "eps_peak", "sigma_peak", "eps_b"):
        out[k] = M.within(row[k], row[f"ref_{k}"], row[f"ref_{k}_err"], row[f"{k}_err"])
    if row["p0"] < 1:
        out["unjam"] = M.within(row["unjam_strain_median"], row["ref_unjam_strain_median"],
                                row.get("ref_unjam_strain_sem", math.nan), row.get("unjam_strain_sem", math.nan))
    else:
        out["unjam"] = None
    return out


def _ref_value(r, obs):
    if obs == "curve":
        return r["curve_error_over_sem"]
    if obs == "pressure":
        return r["pressure_error_over_sem"]
    if obs == "unjam":
        return r.get("ref_unjam_strain_median", math.nan)
    return r.get(f"ref_{obs}", math.nan)


def recommend(rows) -> list:
    """For each P0 and observable: the cheapest variant (mean wall-time ratio to the reference on
    the same range, over phi_g) within one standard error of the reference at every phi_g where
    the reference defines it, among the variants compared over the reference's whole range."""
    out = []
    for p0 in sorted({r["p0"] for r in rows}):
        rs = [r for r in rows if r["p0"] == p0 and "within_1se" in r]
        # only variants compared over the whole range the reference reached (the shorter-range
        # "fine" group is reported in the table, not ranked against longer comparisons)
        e_ref = min([r["strain_range"] for r in rs if r["is_reference"]] or [0.0])
        rs = [r for r in rs if r["strain_range"] >= e_ref - 1e-9]
        names = sorted({r["variant"] for r in rs})
        for obs in OBSERVABLES:
            ok = []
            # the phi_g where the observable is defined for the reference (at some phi_g it may
            # not be: e.g. no stress drop in some curve within the range)
            pg_def = {r["phi_g"] for r in rs if r["is_reference"] and np.isfinite(_ref_value(r, obs))}
            for nm in names:
                g = [r for r in rs if r["variant"] == nm and r["phi_g"] in pg_def]
                vs = [r["within_1se"][obs] for r in g]
                if vs and len(g) == len(pg_def) and all(x is True for x in vs):
                    ok.append((float(np.mean([r["cost_ratio_seconds"] for r in g])), nm, g))
            defined = any(r["within_1se"][obs] is not None for r in rs)
            if not defined or not pg_def:
                out.append(dict(p0=p0, observable=obs, variant=None, note="not defined in the range reached"))
                continue
            ok.sort()
            if not ok:
                out.append(dict(p0=p0, observable=obs, variant=None, note="no variant within 1 SE at every phi_g"))
                continue
            s, nm, g = ok[0]
            out.append(dict(p0=p0, observable=obs, variant=nm, phi_g=sorted(pg_def),
                            seconds_per_strain=float(np.mean([r["seconds_per_strain"] for r in g])),
                            cost_ratio_seconds=s,
                            cost_ratio_iterations=float(np.mean([r["cost_ratio_iterations"] for r in g])),
                            cost_ratio_evaluations=float(np.mean([r["cost_ratio_evaluations"] for r in g])),
                            passing=sorted(x[1] for x in ok),
                            strain_range=float(min(r["strain_range"] for r in g))))
    return out


def cost_n1000(where: Path) -> list:
    """The N = 1000 cost column from the stores there (finished runs only; seg0 complete)."""
    from granshear.store import Store

    rows = []
    ref = None
    for v in B.active_variants(verbose=False):
        for path in sorted(where.glob(f"P*_{v['name']}.h5")):
            try:
                done = Store(path, create=False).run_attrs("seg0").get("complete")
            except (OSError, KeyError, ValueError):
                done = False
            c = load_curve(path) if done else None
            if c is None:
                continue
            e = float(c["strain"][-1])
            k = _cost([c], e)
            row = dict(p0=float(path.stem.split("_")[0][1:]), n=1000, variant=v["name"], strain=e,
                       seconds_per_step=float(np.sum(c["wall_time"][1:]) / max(np.sum(c["trials"][1:]), 1)),
                       pressure_end=float(c["pressure"][-1]), **k)
            if v["name"] == B.REFERENCE:
                ref = row
            rows.append(row)
    for r in rows:
        if ref is not None:
            r["cost_ratio_seconds"] = r["seconds_per_strain"] / ref["seconds_per_strain"]
            r["cost_ratio_evaluations"] = r["evaluations_per_strain"] / ref["evaluations_per_strain"]
    return rows


def analyse(args):
    out = Path(args.out)
    p = json.loads((out / "params.json").read_text())
    variants = B.active_variants(verbose=False)
    planned = {}
    rows, curves_all = [], {}
    t0 = time.perf_counter()
    for p0 in p["p0"]:
        planned = {g: max(B.levels_for(p0, g), default=0.0) for g in sorted({v["group"] for v in B.VARIANTS})}
        for pg in p["phi_g"]:
            data = {}
            for v in variants:
                for s in range(p["samples"]):
                    c = load_curve(B.variant_path(out, p0, pg, s, v["name"]))
                    if c is not None:
                        data.setdefault(v["name"], {})[s] = c
            curves_all[(p0, pg)] = data
            rows += compare(p0, pg, data, variants, p["n"], planned)
    rec = recommend(rows)
    c1000 = cost_n1000(out / "n1000")
    doc = dict(description="AQS fidelity atlas (issue 15): every variant against the reference (step 1e-4, "
                           "tol 1e-11, FIRE) on the same states; see docs/aqs_fidelity.md",
               reference=B.REFERENCE, params=p, generated=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
               rows=rows, recommendation=rec,
               cost_n1000=c1000 or None)
    Path(args.json).write_text(json.dumps(doc, indent=1, default=float))
    data_dir = Path(args.data)
    data_dir.mkdir(parents=True, exist_ok=True)
    for (p0, pg), data in curves_all.items():
        arrs = {}
        for nm, by in data.items():
            for s, c in by.items():
                for k in ("strain", "stress", "pressure"):
                    arrs[f"{nm}/s{s}/{k}"] = c[k].astype(np.float32 if k != "strain" else np.float64)
                arrs[f"{nm}/s{s}/iterations"] = c["iterations"].astype(np.int32)
        if arrs:
            np.savez_compressed(data_dir / f"curves_P{p0:g}_phig{pg:g}.npz", **arrs)
    import aqs_fidelity_plots as P

    figs = P.plot_all(rows, curves_all, Path(args.json).parent, prefix=Path(args.json).stem)
    table = P.markdown_table(rows, rec, doc["cost_n1000"])
    (data_dir / "table.md").write_text(table)
    docp = B.ROOT / "docs" / "aqs_fidelity.md"
    if getattr(args, "doc", True) and docp.exists():  # (--no-doc: another atlas, e.g. N = 256)
        txt = docp.read_text()
        a, b = "<!-- table:begin -->", "<!-- table:end -->"
        if a in txt and b in txt:
            docp.write_text(txt.split(a)[0] + a + "\n" + table + "\n" + b + txt.split(b)[1])
    print(f"analysed {len(rows)} rows in {time.perf_counter() - t0:.0f} s; figures {figs}")
    for r in rec:
        print(r)
