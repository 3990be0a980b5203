"""Scene Fig. 4 (and S11, S12): entropy under shear. phi_j(eps) by decompression at fixed strain
from AQS snapshots, radical-Voronoi volume fluctuations dv2(phi_j) (one master curve over all
phi_g), the Edwards entropy Delta s_Ed(phi_j) -> Delta s_Ed(sigma), fits
Delta s_Ed = s* + c sigma^xi_Ed, and xi_Ed(nu) against the holographic xi = 2/(3 + nu^2/3).

Pipeline per sample (resumable): `granshear.pipeline.sample_task` (swap MC at phi_g -> quench to
P0 -> AQS with snapshots at ``snapshot_strains``), then for each snapshot
`granshear.shear.decompress_to_jamming` (stored as run ``dec_<label>`` in the sample's store;
the jammed state at P -> 0+ is the input of the Voronoi analysis). Killed and restarted with
the same --out, finished samples are skipped, finished decompressions reused. A snapshot that is
itself unjammed (small N near jamming) has no phi_j, only the lower bound phi_j > phi_j_lower =
its own phi (decompress_to_jamming: jammed_input False): it is kept out of the averages and
shown in the phi_j(eps) figure as an upward triangle (and listed in report.md/summary.json).
With ``unjammed = "compress"`` (the central preset) such a snapshot also gets its phi_j from below,
the quench's jamming search from it (run ``cmp_<label>``): reported beside the decompressions
(table_points.csv columns phi_j_cmp, phi_j_cmp_err, n_compressed; open diamonds in Fig. 4A), never
averaged with them nor used in the Edwards chain; a group with no jammed snapshot at all (a random
start near jamming at N = 1000 unjams at the first step) has only those points.

Errors of phi_j, Delta s_Ed, s*, c, xi_Ed and nu: a bootstrap over samples through the whole chain
(`granshear.analysis.EdwardsChainBootstrap`; --set n_boot=200 boot_seed=0), reported at the
paper's phi_r = 0.655 and, given --set phi_r_measured=[phi_j of random-start quenches at this N],
at this protocol's own phi_J too (columns *_meas); without it the report says so.

The s_conf route (Fig. 4B) needs literature tables s_conf(phi_g) and phi_j(phi_g), which
granshear does not ship: give them with --set sconf_table=PATH --set phij_table=PATH (CSV,
see docs/analysis.md) and the route is added to the report; otherwise it is skipped.

Presets (--preset; override any key with --set KEY=VALUE or --config FILE.toml):
  small : N = 64, 3 phi_g x 6 samples, d_eps = 2e-3 to 0.1 (the coarsest step the fidelity atlas,
          docs/aqs_fidelity.md, finds within one standard error of the paper's 1e-4 for the
          average curve and P(eps) at both P0), snapshots every 0.02, coarse decompression steps
          (x20 the paper's), clusters n = 2..24 -- shows the pipeline
  central: N = 1000, the near-jamming samples of the fig3 `deep` run (--set source=FOLDER, default
          runs/fig3_deep; its finished P0 = 1e-2 stores with snapshots at eps = 0, 0.02, ..., 0.2,
          copied in, never written), every phi_g it has; decompression at 5x the paper's steps
          (certified at N = 256, docs/aqs_fidelity.md); clusters n = 50..500 (dv2 not certified at
          this N); random starts included (phi_g "none")
  paper : N = 8000, 6 phi_g x 96 samples, d_eps = 1e-4 to 0.2, snapshots every 0.02, the paper's
          decompression schedule, clusters n = 100..3000 (linear for n >= 1500): a cluster job

Outputs in --out: samples/*.h5, fig4a_phij_vs_strain.png, fig4c_edwards_entropy.png,
figS12_volume_fluctuations.png, table.csv (per phi_g), table_points.csv (per phi_g and strain: phi_j, sigma,
dv2 with errors, the samples and those jammed), summary.json, report.md; random starts of the
source run are the group phi_g "none".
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

from granshear.runstatus import phi_g_order, phi_g_text

PAPER_DEC = [1e-4, 2.5e-5, 5e-6, 1e-6]  # SM S6 decompression steps for P >= 1, >= 0.3, >= 0.03, below

#: this protocol's phi_J at N = 1000: the jamming searches of the fig3 deep run's 8 random starts
#: (docs/data/fig3_deep/prep/prep_random_s0..7.h5, run 'jamming'; mean 0.65106 +- 0.00089, sd 0.0025;
#: tests/test_fig3_deep.py recomputes them), the central preset's second reference phi_r
PHI_J_RANDOM_N1000 = (0.6538516, 0.6507, 0.6539031, 0.6490812, 0.6497828, 0.6466203, 0.6517812, 0.652775)

#: what fig4 does with a snapshot that is already unjammed (no decompression from it): "lower" (its
#: phi is a lower bound of phi_j, kept out of the averages), or "compress" (that too, and its phi_j
#: from below by the quench's jamming search from it, `granshear.jamming_search`, reported beside
#: the decompressions as its own points, never mixed into their averages or the Edwards chain)
UNJAMMED = ("lower", "compress")

PRESETS = {
    "small": dict(n=64, d=3, phi_g=[0.55, 0.60, 0.62], p0=1e-2, samples=6, sweeps=2000, max_strain=0.1, step=2e-3,
                  snap_every=0.02, dec_steps=[2e-3, 5e-4, 1e-4, 2e-5], ns=[2, 4, 6, 8, 10, 12, 16, 20, 24],
                  n_fit_min=8, phi_r=0.655, eps_min=1e-2, x=0.9, dphi0=1e-3, dphi_min=1e-5, dphi_p=1e-4, tol=1e-11,
                  sconf_table="", phij_table="", n_boot=200, boot_seed=0, phi_r_measured=[], unjammed="lower"),
    # central: no samples of its own -- the near-jamming samples of a fig3 run with snapshots
    # (`source`: the deep preset's folder; its finished P0 = 1e-2 stores at every phi_g are copied
    # into --out, never written), decompressed with 5x the paper's steps (certified at N = 256,
    # docs/aqs_fidelity.md). dv2 at N = 1000 is the paper's cluster slope over n <= 400: not the
    # certified estimator the paper's n >= 1500 needs (docs/analysis.md). (n = 500 of 1000 needs a
    # cluster radius ~0.49 L, beyond L/2 in the denser parts of the decompressed sheared states:
    # periodic images, refused by `cluster_neighbours` on the first deep samples, 2026-12-25.)
    # Random starts (no phi_g) are the group phi_g None ("none" in the tables), first.
    "central": dict(n=1000, d=3, source="runs/fig3_deep", phi_g=[], p0=1e-2, samples=0, sweeps=0, max_strain=0.2,
                    step=5e-4, snap_every=0.02, dec_steps=[5e-4, 1.25e-4, 2.5e-5, 5e-6],
                    ns=[50, 100, 150, 200, 300, 400], n_fit_min=100, phi_r=0.655, eps_min=1e-2, x=0.9,
                    dphi0=1e-4, dphi_min=1e-6, dphi_p=1e-4, tol=1e-11, sconf_table="", phij_table="", n_boot=200,
                    boot_seed=0, phi_r_measured=list(PHI_J_RANDOM_N1000), unjammed="compress"),
    "paper": dict(n=8000, d=3, phi_g=[0.598, 0.61, 0.62, 0.63, 0.643, 0.655], p0=1e-2, samples=96, sweeps=100000,
                  max_strain=0.2, step=1e-4, snap_every=0.02, dec_steps=PAPER_DEC,
                  ns=[100, 250, 500, 750, 1000, 1500, 2000, 2500, 3000], n_fit_min=1500, phi_r=0.655, eps_min=1e-2,
                  x=0.9, dphi0=1e-4, dphi_min=1e-6, dphi_p=1e-5, tol=1e-11, sconf_table="", phij_table="",
                  n_boot=200, boot_seed=0, phi_r_measured=[], unjammed="lower"),
}


#: the parameters only the analysis reads (cluster sizes, fit windows, references, bootstrap, user
#: tables): a run folder may be analysed again with other values (params.json records each change,
#: ``analysis_changes``); the samples and decompressions stored do not depend on them
ANALYSIS_KEYS = ("ns", "n_fit_min", "phi_r", "eps_min", "x", "n_boot", "boot_seed", "phi_r_measured", "sconf_table",
                 "phij_table")


def snapshot_strains(p) -> list:
    k = int(round(p["max_strain"] / p["snap_every"]))
    return [round(i * p["snap_every"], 10) for i in range(k + 1)]


def source_tasks(p: dict) -> list:
    """With ``source`` (a fig3 run folder): one task per finished sample store there at P0 =
    ``p0`` with snapshots and a phi_g (key = its store name); read only."""
    from granshear.ensemble import sample_is_complete
    from granshear.store import Store

    src = Path(p["source"]) / "samples"
    if not src.is_dir():
        raise SystemExit(f"error: source {p['source']} is not a run folder with samples/ (the fig3 run whose "
                         "snapshots this preset decompresses)")
    tasks = []
    for path in sorted(src.glob("*.h5")):
        if not sample_is_complete(path, "sample"):
            continue
        rec = Store(path, create=False).run_attrs("sample")["params"]
        if rec.get("p0") != p["p0"] or not rec.get("snapshot_strains"):
            continue
        tasks.append(dict(key=path.stem, source=str(path.resolve()), n=rec["n"], d=rec["d"], phi_g=rec["phi_g"],
                          p0=rec["p0"], seed=rec["seed"], tol=rec["tol"], snapshot_strains=list(rec["snapshot_strains"]),
                          dec_steps=list(p["dec_steps"]), dphi0=rec["dphi0"], dphi_min=rec["dphi_min"],
                          unjammed=p.get("unjammed", "lower")))
    return tasks


def tasks_for(p: dict) -> list:
    if p.get("source"):
        return source_tasks(p)
    tasks = []
    for pg in p["phi_g"]:
        for s in range(p["samples"]):
            tasks.append(dict(key=f"phig{pg:g}_s{s}", n=p["n"], d=p["d"], phi_g=pg, sweeps=p["sweeps"], p0=p["p0"],
                              max_strain=p["max_strain"], step=p["step"], seed=s, tol=p["tol"], dphi0=p["dphi0"],
                              dphi_min=p["dphi_min"], dphi_p=p["dphi_p"], snapshot_strains=snapshot_strains(p),
                              dec_steps=list(p["dec_steps"]), unjammed=p.get("unjammed", "lower")))
    return tasks


def _schedule(steps):
    a, b, c, e = (float(x) for x in steps)

    def sched(P):
        return -(a if P >= 1.0 else b if P >= 0.3 else c if P >= 0.03 else e)

    return sched


def _dphi_of_p(P):
    # the same phi - phi_j(P) relation as pipeline.estimate_sample_seconds' compression term
    return 0.03 * math.sqrt(min(1.0, P / 10.0))


def estimate_core_seconds(p: dict, tasks=None) -> float:
    """Pipeline cost (`granshear.pipeline.estimate_sample_seconds`) plus the decompressions:
    each snapshot decompressed from ~3 P0 (sheared states dilate) through the pressure bands of
    the schedule, ~0.04 s x (N/256)^1.3 per minimisation (the quench's figure), plus Voronoi
    (~0.3 ms per particle)."""
    from granshear.pipeline import estimate_sample_seconds

    total = 0.0
    for t in (tasks_for(p) if tasks is None else tasks):
        base = {k: v for k, v in t.items() if k not in ("key", "dec_steps", "source", "unjammed")}
        total += 0.0 if t.get("source") else estimate_sample_seconds(base)
        P0 = 3 * p["p0"]
        bands = [(1.0, math.inf), (0.3, 1.0), (0.03, 0.3), (0.0, 0.03)]
        n_dec = 0.0
        for (lo, hi), step in zip(bands, p["dec_steps"]):
            if P0 > lo:
                n_dec += (_dphi_of_p(min(P0, hi)) - _dphi_of_p(lo)) / step
        n_dec += 20
        total += len(t["snapshot_strains"]) * (n_dec * 0.04 * (p["n"] / 256) ** 1.3 + 3e-4 * p["n"])
    return total


def fig4_task(task: dict, path) -> dict:
    """sample_task (AQS with snapshots) then decompression of every snapshot; run 'fig4' marks done."""
    from granshear.pipeline import sample_task
    from granshear.shear import decompress_to_jamming
    from granshear.store import Store

    if task.get("unjammed", "lower") not in UNJAMMED:
        raise ValueError(f"unjammed must be one of {UNJAMMED}, got {task.get('unjammed')!r}")
    t = {k: v for k, v in task.items() if k not in ("dec_steps", "unjammed")}
    if t.get("source"):  # (a finished sample of another run: copied in whole, the source never written)
        import os
        import shutil

        path = Path(path)
        if not path.exists():
            tmp = path.with_name(path.name + ".copy")
            shutil.copyfile(t["source"], tmp)
            os.replace(tmp, path)
        st = Store(path)
        summary = dict(st.run_attrs("sample")["result"])
    else:
        summary = sample_task(t, path)
        st = Store(path)
    labels = [lab for lab in st.run_packings("shear") if lab.startswith("step") or lab == "final"]
    decs = []
    for lab in sorted(labels):
        pk = st.read_run_packing("shear", lab)
        run = f"dec_{lab}"
        if st.has_run(run) and st.run_attrs(run).get("complete"):
            decs.append(st.run_attrs(run)["result"])
            continue
        # resume=True: an interrupted decompression continues from its stored checkpoint; a sheared
        # state that is itself unjammed (small N near jamming) comes back flagged (jammed_input False,
        # phi_j NaN, phi_j > phi_j_lower): no phi_j at this strain, kept out of the averages, plotted
        # as a lower bound
        res = decompress_to_jamming(pk, schedule=_schedule(task["dec_steps"]), tol=task["tol"], store=st, run=run,
                                    resume=True)
        decs.append(res.summary())
    summary.update(n_decompressions=len(decs), n_unjammed=sum(1 for d in decs if not np.isfinite(d["phi_j"])))
    if task.get("unjammed") == "compress":  # (an unjammed snapshot: its phi_j from below, the quench's search)
        from granshear.jamming_search import jamming_search

        n_cmp = 0
        for lab in sorted(labels):
            if np.isfinite(st.run_attrs(f"dec_{lab}")["result"]["phi_j"]):
                continue
            run = f"cmp_{lab}"
            if not (st.has_run(run) and st.run_attrs(run).get("complete")):
                jamming_search(st.read_run_packing("shear", lab), store=st, run=run, resume=True, tol=task["tol"],
                               dphi0=task["dphi0"], dphi_min=task["dphi_min"])
            n_cmp += 1
        summary["n_compressed"] = n_cmp
    st.create_run("fig4", "fig4", {k: v for k, v in task.items() if k != "key"}, overwrite=True)
    st.finish_run("fig4", summary)
    return summary


def by_phi_g(groups: dict) -> list:
    """The (phi_g, group) items of ``groups`` in the order of the tables: random starts (phi_g None) first."""
    return sorted(groups.items(), key=lambda kv: phi_g_order(kv[0]))


def collect(p, out, tasks=None):
    """Per phi_g: stress-strain curves (one per sample); per (phi_g, strain): phi_j of each sample
    jammed there, its jammed packing and the sample (index into the curves); ``lower``: (strain,
    phi_j_lower, sample key) of each decompression whose input was already unjammed (phi_j NaN;
    phi_j > phi_j_lower). ``tasks``: the samples to read (default: every task of ``p``)."""
    from granshear.store import Store

    data = {}
    for t in (tasks_for(p) if tasks is None else tasks):
        st = Store(out / "samples" / f"{t['key']}.h5", create=False)
        g = data.setdefault(t["phi_g"], dict(curves=[], dec={}, lower=[], cmp={}))
        lg = st.read_log("shear")
        g["curves"].append((lg["strain"], lg["stress"]))
        for run in st.runs():
            if run.startswith("cmp_") and st.run_attrs(run).get("complete"):
                eps = round(float(st.run_attrs("dec_" + run[4:])["result"]["strain"]), 10)
                g["cmp"].setdefault(eps, []).append(float(st.run_attrs(run)["result"]["phi_j"]))
                continue
            if not run.startswith("dec_"):
                continue
            a = st.run_attrs(run)
            if not np.isfinite(a["result"]["phi_j"]):
                res = a["result"]
                lower = res.get("phi_j_lower", res.get("phi_unjammed", math.nan))  # stores before phi_j_lower
                g["lower"].append((round(float(res["strain"]), 10), float(lower), t["key"]))
                continue
            eps = round(float(a["result"]["strain"]), 10)
            d = g["dec"].setdefault(eps, dict(phi_j=[], packings=[], samples=[]))
            d["phi_j"].append(float(a["result"]["phi_j"]))
            d["packings"].append(st.read_run_packing(run, "jammed"))
            d["samples"].append(len(g["curves"]) - 1)
    return data


def references(p) -> tuple:
    """The phi_r of the Edwards entropy: (list, note). The paper's ``phi_r`` (its N = 8000
    J-point), and this protocol's phi_J at the N used when ``phi_r_measured`` (random-start
    phi_j values) is given (`granshear.analysis.reference_density`)."""
    from granshear.analysis import reference_density

    from granshear.analysis import PHI_J_POINT

    own = f"phi_r = {p['phi_r']:g}" + (" (the paper's N = 8000 J-point)" if p["phi_r"] == PHI_J_POINT else "")
    if not p.get("phi_r_measured"):
        return [p["phi_r"]], (f"phi_r_measured not given: only {own}; give this protocol's phi_J at N = {p['n']} "
                              "with --set phi_r_measured=[...] (phi_j of random-start quenches)")
    m = reference_density(p["phi_r_measured"])
    note = (f"{own} and phi_r = {m['phi_r']:.5g} (this protocol's phi_J at N = {p['n']}: mean of {m['n']} random-start "
            f"phi_j, SEM {m['phi_r_err']:.2g}; held fixed in the bootstrap)")
    return ([p["phi_r"]] if m["phi_r"] == p["phi_r"] else [p["phi_r"], m["phi_r"]]), note


def edwards_samples(g) -> list:
    """The per-sample inputs of `granshear.analysis.EdwardsChainBootstrap` of a collected group:
    each sample's curve, its jammed strains, phi_j and packings."""
    from granshear.analysis import EdwardsSample

    per = [([], [], []) for _ in g["curves"]]
    for eps, d in sorted(g["dec"].items()):
        for k, pj, pk in zip(d["samples"], d["phi_j"], d["packings"]):
            per[k][0].append(eps), per[k][1].append(pj), per[k][2].append(pk)
    return [EdwardsSample(np.asarray(c[0], float), np.asarray(c[1], float), np.array(e, float), np.array(pj, float),
                          packings=tuple(pk)) for c, (e, pj, pk) in zip(g["curves"], per)]


def jammed_groups(data) -> dict:
    """The collected groups with at least one jammed decompression: those the Edwards chain reads
    (a group none of whose snapshots is jammed -- e.g. random starts that unjam under shear -- is
    reported beside, `beside_rows`, only)."""
    return {pg: g for pg, g in data.items() if any(d["phi_j"] for d in g["dec"].values())}


def analyse(data, p):
    """Per phi_g the full-data chain and its bootstrap over samples
    (`granshear.analysis.EdwardsChainBootstrap`, ``n_boot`` replicas, ``boot_seed``), for each
    phi_r of `references`: (groups, master curve at ``phi_r``, s_conf route or None)."""
    from granshear.analysis import EdwardsChainBootstrap
    from granshear.analysis.join import _xi_err

    refs, _ = references(p)
    chained = jammed_groups(data)
    if not chained:
        raise ValueError("no group has a jammed decompression: every snapshot was already unjammed (see the lower "
                         "bounds, and with unjammed = 'compress' their phi_j from below)")
    boot = EdwardsChainBootstrap(phi_r=refs, n_boot=p["n_boot"], seed=p["boot_seed"], eps_min=p["eps_min"], x=p["x"],
                                 ns=p["ns"], n_fit_min=p["n_fit_min"]).compute(
        {pg: edwards_samples(g) for pg, g in chained.items()})
    ed = boot.master_curve(p["phi_r"])
    if ed is None:
        raise ValueError(f"the dv2 master curve could not be fitted: {boot.estimate(boot.labels[0])['messages']}")
    groups = {pg: _group_row(boot, pg, data[pg], p, refs) for pg in boot.labels}
    for r in groups.values():
        ok = np.isfinite(r["nu"])
        r["xi_holo_err"] = float(_xi_err(r["nu"], r["nu_err"])) if ok else math.nan
    return groups, ed, _sconf_route(groups, p)


def _group_row(boot, pg, g, p, refs) -> dict:
    """One group's numbers for the figures and tables (the scene's names), bootstrap included."""
    est, avg = boot.estimate(pg, p["phi_r"]), boot.average(pg)
    r = dict(strain=avg.strain, stress=avg.mean, sem=avg.sem, n_samples=len(g["curves"]), nu=est["nu"],
             nu_err=est["nu_err"])
    if "nu" in est["messages"]:
        r["nu_message"] = est["messages"]["nu"]
    low = sorted(g.get("lower", []))
    ins = np.isfinite(est["sigma"])
    r.update(eps_dec=est["eps"], phi_j=est["phi_j"], phi_j_err=est["phi_j_err"], dv2=est["dv2"],
             dv2_err=est["dv2_err"], var_n=[vf.variance for vf in boot.volume_fluctuations(pg)],
             n_jammed=est["n_jammed"].astype(int), eps_lower=np.array([x[0] for x in low], float),
             phi_j_lower=np.array([x[1] for x in low], float), lower_keys=[x[2] for x in low],
             sigma_s=est["sigma"][ins], delta_s=est["delta_s"][ins], delta_s_err=est["delta_s_err"][ins])
    fit = boot.fit(pg, p["phi_r"])
    r.update(xi_Ed=est["xi_Ed"], xi_Ed_err=est["xi_Ed_err"], s_star=est["s_star"], c_Ed=est["c"], fit=fit)
    if fit is None:
        r["xi_message"] = est["messages"].get("xi_Ed", "")
    r["xi_holo"] = est["xi_holo"]
    r["boot"] = {ref: next(x for x in boot.summary(ref) if x["group"] == pg) for ref in refs}
    r["boot_points"] = {ref: [x for x in boot.points(ref) if x["group"] == pg] for ref in refs}
    return r


def _sconf_route(groups, p):
    """The s_conf route (Fig. 4B) from the user tables, or None without them."""
    if not (p.get("sconf_table") and p.get("phij_table")):
        return None
    from granshear.analysis import ConfigurationalEntropyRoute

    sconf = {}
    for pg, r in groups.items():
        try:
            cr = ConfigurationalEntropyRoute(p["sconf_table"], p["phij_table"]).compute(
                r["eps_dec"], r["phi_j"], r["strain"], r["stress"])
            sconf[pg] = dict(sigma=cr.sigma, s_conf=cr.s_conf, xi=cr.xi, xi_err=cr.xi_err, n_dropped=cr.n_dropped)
        except (ValueError, RuntimeError) as exc:
            sconf[pg] = dict(xi=math.nan, xi_err=math.nan, message=str(exc))
    return sconf


def main(argv=None):
    from granshear.ensemble import run_ensemble
    from granshear.workflow import format_cost, prepare_out, resolve_params, scene_parser, write_report

    ap = scene_parser(__doc__, PRESETS, "runs/fig4_entropy")
    ap.add_argument("--analyse-finished", action="store_true",
                    help="run nothing: analyse the samples of --out whose decompressions are all finished (a "
                         "run longer than a session; the report counts them against the samples planned)")
    p, args = resolve_params(ap, PRESETS, argv)
    if p.get("unjammed", "lower") not in UNJAMMED:
        raise SystemExit(f"error: parameter unjammed must be one of {UNJAMMED} (what to do with a snapshot already "
                         f"unjammed), got {p['unjammed']!r}")
    tasks = tasks_for(p) if not (p.get("source") and not (Path(p["source"]) / "samples").is_dir()
                                 and args.estimate_only) else []
    workers = 1 if args.serial else (args.workers or os.cpu_count() or 1)
    print(f"fig4_entropy, preset '{p['preset']}': {len(tasks)} samples, N = {p['n']}, "
          f"{len(snapshot_strains(p))} decompressions per sample")
    if p.get("source") and not tasks:  # (nothing finished there yet: the cost of one sample's decompressions)
        one = dict(key="one", n=p["n"], snapshot_strains=snapshot_strains(p), source="-")
        print(f"source {p['source']}: no finished P0 = {p['p0']:g} sample with snapshots yet (the fig3 deep run makes "
              "them); per such sample:")
        print(format_cost(estimate_core_seconds(p, [one]), 1, workers))
        if args.estimate_only:
            return 0
        raise SystemExit(f"error: no samples to decompress in source {p['source']}")
    print(format_cost(estimate_core_seconds(p), len(tasks), workers))
    if args.estimate_only:
        return 0
    if args.analyse_finished and not (Path(args.out) / "params.json").is_file():
        raise SystemExit(f"error: --analyse-finished: {args.out} is not a run folder of this scene (no params.json)")
    out = prepare_out(args.out, p, analysis_keys=ANALYSIS_KEYS)
    if args.analyse_finished:
        from granshear.ensemble import sample_is_complete

        done = [t for t in tasks if sample_is_complete(out / "samples" / f"{t['key']}.h5", "fig4")]
        if not done:
            raise SystemExit(f"error: --analyse-finished: no finished sample in {out / 'samples'}")
        print(f"analysing the {len(done)} finished samples (of {len(tasks)}): "
              f"{', '.join(t['key'] for t in done)}")
    else:
        t0 = time.perf_counter()
        run_ensemble(fig4_task, tasks, out / "samples", serial=args.serial, n_workers=args.workers,
                     scheduler=args.scheduler, run_name="fig4")
        print(f"samples done in {time.perf_counter() - t0:.0f} s")
        done = tasks
    data = collect(p, out, done)
    beside = beside_rows(data)
    if not jammed_groups(data):
        return beside_only(data, beside, p, out)
    groups, ed, sconf = analyse(data, p)
    figs = plot(groups, ed, sconf, p, out, beside)
    rows, pts, boot = table_rows(groups, sconf, p), point_rows(groups, p), bootstrap_rows(groups)
    write_csv(out / "table.csv", rows)
    write_csv(out / "table_points.csv", merge_points(point_table(pts), beside))
    lower = lower_bound_rows(groups)
    verdict = claim(groups)
    from granshear.analysis import claims_table

    verdicts = paper_claims(rows, pts)
    refs, ref_note = references(p)
    (out / "summary.json").write_text(json.dumps(dict(rows=rows, points=pts, lower_bounds=lower, beside=beside,
                                                      master_curve=ed.coefficients.tolist(), verdict=verdict,
                                                      claims=[v.as_dict() for v in verdicts],
                                                      bootstrap=dict(n_boot=p["n_boot"], seed=p["boot_seed"],
                                                                     phi_r=refs, phi_r_note=ref_note, rows=boot)),
                                                 indent=1, default=float))
    sections = [
        ("Jamming density under shear (Fig. 4A)", "phi_j(eps): mean over samples of the last jammed state of a "
         "decompression at fixed strain from each AQS snapshot (error bars: standard error over samples; "
         "n_jammed: samples still jammed at that strain -- small-N sheared states can unjam and have no phi_j). "
         f"{len(lower)} snapshot(s) were already unjammed (no phi_j: their phi_j is above the snapshot's own phi): "
         "upward triangles in the figure, one per sample, left out of the averages and of everything below "
         "(so points with few jammed samples are biased to the samples that stayed jammed)"
         + (": table below." if lower else "."), [figs[0]], pts),
        *([("Lower bounds of phi_j (unjammed snapshots)", "phi_j > phi_j_lower for these samples and strains.",
            [], lower)] if lower else []),
        ("Volume fluctuations (Fig. S12)", f"Var(V_n) against n (left, V in units of the mean grain volume) and "
         f"dv2 (slope for n >= {p['n_fit_min']}) against phi_j with the quadratic master curve, coefficients "
         f"{np.array2string(ed.coefficients, precision=4)} (paper: 0.3173, -0.8057, 0.5445 for N = 8000).",
         [figs[2]]),
        ("Edwards entropy (Fig. 4C)", "Delta s_Ed(sigma) with phi_r = "
         f"{p['phi_r']}, fits s* + c sigma^xi_Ed (lines); right (the inset of Fig. 4C): xi_Ed(nu) and the holographic "
         f"xi = 2/(3 + nu^2/3). {verdict}", [figs[1]], rows),
        ("Errors of Delta s_Ed and xi_Ed: bootstrap over samples", f"{p['n_boot']} replicas (seed {p['boot_seed']}, "
         "`granshear.analysis.EdwardsChainBootstrap`): each draws every phi_g group's samples with replacement; the "
         "same draw gives its phi_j(eps), dv2 (its jammed packings pooled) and sigma(eps), then the master curve "
         "through all groups, Delta s_Ed, the fit s* + c sigma^xi_Ed, nu and dxi = xi_Ed - xi(nu) as above. "
         "*_boot_err: std over the successful replicas x sqrt(n/(n-1)); p16, p84: percentiles; fail_fraction and "
         "failures: replicas whose chain failed, by reason (never dropped silently). Not resampled: the master "
         f"curve's quadratic form, phi_r, the fit windows. References: {ref_note}. phi_r moves Delta s_Ed(phi_j) by "
         "A + B/phi_j, B = 1/chi of the old phi_r counted from the new: s* absorbs A, not B/phi_j, so xi_Ed depends "
         "on phi_r (docs/analysis.md).", [], [{k: (_failures_text(v) if k == "failures" else v) for k, v in b.items()}
                                               for b in boot]),
        ("The paper's claims at this size", "Each claim read off the tables above at 2 sigma and at 3 sigma "
         "(`granshear.analysis.evaluate_claims`): phi_j(eps) per phi_g from the decompression points (errors and "
         "samples: the jammed samples at each strain), xi_Ed from the per-phi_g table (errors: the fits'; xi_Ed "
         "against the holographic xi with both errors in quadrature, decided only where they are below "
         f"{XI_RESOLUTION:g}). To decide at 2 sigma: the samples per group that would decide a claim not resolved, "
         "if its values stay and the errors scale as 1/sqrt(n).", [], claims_table(verdicts)),
    ]
    write_report(out, "Fig. 4 — entropy under shear", p, sections)
    print(verdict)
    print(f"report: {out / 'report.md'}")
    return 0


#: bootstrap statistics in the tables: (summary key, column name) for each quantity
_BOOT_COLUMNS = (("xi_Ed", "xi_Ed"), ("s_star", "s_star"), ("c", "c_Ed"), ("nu", "nu"), ("xi_holo", "xi_holo"),
                 ("dxi", "dxi"))


def _boot_cols(b, suffix="") -> dict:
    """table.csv columns of one bootstrap summary row: ``<name><suffix>_boot_err``, p16, p84."""
    out = {}
    for key, col in _BOOT_COLUMNS:
        out.update({f"{col}{suffix}_boot_err": b[f"{key}_boot_err"], f"{col}{suffix}_p16": b[f"{key}_p16"],
                    f"{col}{suffix}_p84": b[f"{key}_p84"]})
    out[f"boot_fail_fraction{suffix}"] = b["fail_fraction"]
    return out


def table_rows(groups, sconf, p) -> list:
    """table.csv: per phi_g the full-data numbers (fit errors), the bootstrap's (``*_boot_err``,
    ``*_p16``, ``*_p84``, ``boot_fail_fraction``) at phi_r and, with ``phi_r_measured``, the same
    at this protocol's phi_J (suffix ``_meas``)."""
    refs, _ = references(p)
    rows = []
    for pg, r in by_phi_g(groups):
        b = r["boot"][p["phi_r"]]
        row = dict(phi_g=pg, samples=r["n_samples"], phi_j_0=float(r["phi_j"][0]), phi_j_end=float(r["phi_j"][-1]),
                   nu=r["nu"], nu_err=r["nu_err"], xi_Ed=r["xi_Ed"], xi_Ed_err=r["xi_Ed_err"], s_star=r["s_star"],
                   c_Ed=r["c_Ed"], xi_holo=r["xi_holo"], xi_holo_err=r["xi_holo_err"], dxi=b["dxi"], **_boot_cols(b))
        if len(refs) > 1:
            m = r["boot"][refs[1]]
            row.update(phi_r_meas=refs[1], xi_Ed_meas=m["xi_Ed"], s_star_meas=m["s_star"], c_Ed_meas=m["c"],
                       dxi_meas=m["dxi"], **{k: v for k, v in _boot_cols(m, "_meas").items()
                                             if not k.startswith(("nu_", "xi_holo_"))})
        if sconf:
            row.update(xi_sconf=sconf[pg]["xi"], xi_sconf_err=sconf[pg]["xi_err"])
        rows.append(row)
    return rows


def write_csv(path: Path, rows: list):
    """``rows`` (dicts with the same keys) as CSV; phi_g None (random starts) written "none"."""
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows([dict(r, phi_g=phi_g_text(r["phi_g"])) if "phi_g" in r else r for r in rows])


#: the columns of table_points.csv (and docs/data/fig4_central_table.csv), in this order first
POINT_COLUMNS = ("phi_g", "strain", "samples", "n_jammed", "phi_j", "phi_j_err", "sigma", "sigma_err", "dv2",
                 "dv2_err")


def point_table(points) -> list:
    """table_points.csv: one row per (phi_g, strain) of `point_rows`, `POINT_COLUMNS` first
    (sigma_err: the bootstrap error of sigma over samples), the rest after."""
    rows = [dict(r, sigma_err=r["sigma_boot_err"]) for r in points]
    return [dict({k: r[k] for k in POINT_COLUMNS}, **{k: v for k, v in r.items() if k not in POINT_COLUMNS})
            for r in rows]


def point_rows(groups, p) -> list:
    """summary.json points: per (phi_g, strain) phi_j (SEM and bootstrap errors), dv2, and
    Delta s_Ed with its bootstrap errors at each phi_r (suffix ``_meas``: the measured one)."""
    refs, _ = references(p)
    out = []
    for pg, r in by_phi_g(groups):
        bp = [r["boot_points"][ref] for ref in refs]
        for j, (e, m, a, b, c, dd) in enumerate(zip(r["eps_dec"], r["n_jammed"], r["phi_j"], r["phi_j_err"], r["dv2"],
                                                    r["dv2_err"])):
            row = dict(phi_g=pg, strain=float(e), samples=r["n_samples"], n_jammed=int(m), phi_j=float(a),
                       phi_j_err=float(b), dv2=float(c), dv2_err=float(dd))
            x = bp[0][j]
            row.update({k: x[k] for k in ("phi_j_boot_err", "phi_j_p16", "phi_j_p84", "dv2_boot_err", "sigma",
                                          "sigma_boot_err", "delta_s", "delta_s_boot_err", "delta_s_p16",
                                          "delta_s_p84")})
            if len(bp) > 1:
                row.update({k.replace("delta_s", "delta_s_meas"): bp[1][j][k]
                            for k in ("delta_s", "delta_s_boot_err", "delta_s_p16", "delta_s_p84")})
            out.append(row)
    return out


def bootstrap_rows(groups) -> list:
    """The bootstrap summary of every (phi_g, phi_r), side by side (`EdwardsChainBootstrap.summary`)."""
    keep = ("phi_r", "n_samples", "n_boot", "xi_Ed", "xi_Ed_boot_err", "xi_Ed_p16", "xi_Ed_p84", "s_star",
            "s_star_boot_err", "c", "c_boot_err", "nu", "nu_boot_err", "dxi", "dxi_boot_err", "n_ok", "fail_fraction",
            "nu_fail_fraction", "failures")
    return [dict(phi_g=pg, **{k: b[k] for k in keep}) for pg, r in by_phi_g(groups) for b in r["boot"].values()]


def _failures_text(f: dict) -> str:
    return "; ".join(f"{n} x {why}" for why, n in f.items()) or "none"


def beside_rows(data) -> list:
    """Per (phi_g, strain) of every collected group, what the decompressions' averages leave out:
    ``n_lower`` snapshots already unjammed (phi_j > their phi) and, where they were compressed
    (unjammed = 'compress'), their phi_j from below: ``phi_j_cmp`` mean +- SEM over ``n_compressed``."""
    rows = []
    for pg, g in by_phi_g(data):
        low = {}
        for e, *_ in g.get("lower", []):
            low[e] = low.get(e, 0) + 1
        for e in sorted(set(low) | set(g.get("cmp", {}))):
            c = np.asarray(g.get("cmp", {}).get(e, []), float)
            rows.append(dict(phi_g=pg, strain=float(e), n_lower=low.get(e, 0), n_compressed=int(c.size),
                             phi_j_cmp=float(c.mean()) if c.size else math.nan,
                             phi_j_cmp_err=float(c.std(ddof=1) / np.sqrt(c.size)) if c.size > 1 else math.nan))
    return rows


def beside_only(data, beside, p, out: Path) -> int:
    """The outputs of a run none of whose snapshots is jammed (no decompression, no Edwards
    chain): table_points.csv from `beside_rows`, Fig. 4A with the lower bounds and the compressed
    snapshots, summary.json saying so. Returns 0 (the run did what it could)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    msg = (f"no jammed snapshot in {sum(len(g['curves']) for g in data.values())} samples: no decompression, no "
           "Edwards chain; only lower bounds" + (" and the compressed snapshots' phi_j from below" if
                                                 any(b["n_compressed"] for b in beside) else ""))
    if beside:
        write_csv(out / "table_points.csv", merge_points([], beside))
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    plot_phi_j(ax, {}, p, None, beside)
    for pg, g in by_phi_g(data):
        if g["lower"]:
            ax.plot([x[0] for x in g["lower"]], [x[1] for x in g["lower"]], "^", mfc="none", color="0.35", ls="none")
    fig.tight_layout()
    fig.savefig(out / "fig4a_phij_vs_strain.png", dpi=120)
    plt.close(fig)
    (out / "summary.json").write_text(json.dumps(dict(message=msg, beside=beside), indent=1, default=float))
    print(f"fig4: {msg}; wrote {out / 'table_points.csv'}, {out / 'fig4a_phij_vs_strain.png'}")
    return 0


def merge_points(points: list, beside: list) -> list:
    """table_points.csv: the decompression points (`point_table`) with the `beside_rows` columns
    joined on (phi_g, strain); a strain with no jammed decompression gets a row of its own."""
    extra = {(b["phi_g"], b["strain"]): b for b in beside}
    blank = dict(n_lower=0, n_compressed=0, phi_j_cmp=math.nan, phi_j_cmp_err=math.nan)
    out = [dict(r, **{k: extra.get((r["phi_g"], r["strain"]), blank)[k] for k in blank}) for r in points]
    have = {(r["phi_g"], r["strain"]) for r in points}
    cols = list(points[0]) if points else list(POINT_COLUMNS)
    for b in beside:
        if (b["phi_g"], b["strain"]) not in have:
            row = {k: math.nan for k in cols}
            row.update(phi_g=b["phi_g"], strain=b["strain"], n_jammed=0, **{k: b[k] for k in blank})
            out.append(row)
    return sorted(out, key=lambda r: (phi_g_order(r["phi_g"]), r["strain"]))


def lower_bound_rows(groups) -> list:
    """One row (phi_g, strain, sample, phi_j_lower) per decompression whose input was unjammed."""
    return [dict(phi_g=pg, strain=float(e), sample=key, phi_j_lower=float(v))
            for pg, r in by_phi_g(groups)
            for e, v, key in zip(r.get("eps_lower", []), r.get("phi_j_lower", []), r.get("lower_keys", []))]


def plot_phi_j(ax, groups, p, colors=None, beside=()):
    """Fig. 4A into ``ax``: mean phi_j(eps) over the jammed samples (circles, standard error), and
    for each decompression whose input was already unjammed its lower bound phi_j_lower (upward
    triangles, open, the colour of its phi_g; one grey legend entry); ``beside`` (`beside_rows`):
    the compressed unjammed snapshots' phi_j from below (diamonds, dashed), and the groups without
    a jammed decompression by them alone. Returns the triangles' artists."""
    import matplotlib.pyplot as plt

    keys = sorted(set(groups) | {b["phi_g"] for b in beside}, key=phi_g_order)
    col = colors or {k: plt.cm.viridis(i / max(len(keys) - 1, 1)) for i, k in enumerate(keys)}
    low = []
    for k in keys:
        b = [x for x in beside if x["phi_g"] == k and x["n_compressed"]]
        if b:
            ax.errorbar([x["strain"] for x in b], [x["phi_j_cmp"] for x in b],
                        yerr=np.nan_to_num([x["phi_j_cmp_err"] for x in b]), fmt="D--", mfc="none", color=col[k],
                        label=f"$\\varphi_g$ = {phi_g_text(k)}: unjammed snapshots compressed (from below)")
        if k not in groups:
            continue
        r = groups[k]
        ax.errorbar(r["eps_dec"], r["phi_j"], yerr=np.nan_to_num(r["phi_j_err"]), fmt="o-", color=col[k],
                    label=f"$\\varphi_g$ = {phi_g_text(k)}")
        el, pl = np.asarray(r.get("eps_lower", []), float), np.asarray(r.get("phi_j_lower", []), float)
        if el.size:
            (h,) = ax.plot(el, pl, "^", mfc="none", color=col[k], ms=7, ls="none")
            low.append(h)
    if low:  # one legend entry, in grey: the colour of each triangle is its phi_g's
        ax.plot([], [], "^", mfc="none", color="0.35", ms=7, ls="none",
                label="lower bound: $\\varphi_j > \\varphi$ of a snapshot already unjammed (one per sample)")
    ax.set(xlabel="strain $\\epsilon$", ylabel="jamming density $\\varphi_j$",
           title=f"$P_0$ = {p['p0']:g}, N = {p['n']}")
    ax.legend(fontsize=8)
    return low


#: NOTE: an error of 0.1 in xi_Ed - xi_holo is the holographic xi's whole change between nu = 1
#: and 2 (0.60 to 0.46): a wider one cannot tell agreement from an exponent that ignores nu
XI_RESOLUTION = 0.1


def _claims():
    """The paper's claims that Fig. 4 tests, as data (`granshear.analysis.Claim`): (those read
    off the decompression points, one verdict per phi_g; those read off the per-phi_g table)."""
    from granshear.analysis import Claim

    points = [Claim("phi_j_falls_with_strain", "shear lowers the jamming density: phi_j falls with eps", "phi_j",
                    "falls", "Fig. 4A", per="phi_g", label="strain")]
    rows = [Claim("xi_Ed_holographic", "xi_Ed is the holographic exponent 2/(3 + nu^2/3)", "xi_Ed", "=",
                  "Fig. 4C inset", "xi_holo", resolution=XI_RESOLUTION),
            Claim("xi_Ed_falls_with_nu", "xi_Ed falls as nu grows", "xi_Ed", "falls", "Fig. 4C inset",
                  against="nu")]
    return points, rows


POINT_CLAIMS, ROW_CLAIMS = _claims()


def paper_claims(rows, points) -> list:
    """`POINT_CLAIMS` read off the decompression points (samples: their jammed samples) and
    `ROW_CLAIMS` off the per-phi_g table: a list of `granshear.analysis.Verdict`."""
    from granshear.analysis import evaluate_claims

    return evaluate_claims(POINT_CLAIMS, points, samples="n_jammed") + evaluate_claims(ROW_CLAIMS, rows)


def claim(groups) -> str:
    lines = []
    for pg, r in by_phi_g(groups):
        d = r["phi_j"][-1] - r["phi_j"][0]
        lines.append(f"phi_g = {phi_g_text(pg)}: phi_j changes by {d:+.4f} from eps = {r['eps_dec'][0]:g} to "
                     f"{r['eps_dec'][-1]:g}; xi_Ed = {r['xi_Ed']:.3g} +- {r['xi_Ed_err']:.2g} vs holographic "
                     f"{r['xi_holo']:.3g} +- {r['xi_holo_err']:.2g} (nu = {r['nu']:.3g})")
    return "; ".join(lines)


def plot(groups, ed, sconf, p, out: Path, beside=()):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = sorted(groups, key=phi_g_order)
    every = sorted(set(keys) | {b["phi_g"] for b in beside}, key=phi_g_order)
    col = {k: plt.cm.viridis(i / max(len(every) - 1, 1)) for i, k in enumerate(every)}
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    plot_phi_j(ax, groups, p, col, beside)
    fig.tight_layout()
    f1 = out / "fig4a_phij_vs_strain.png"
    fig.savefig(f1, dpi=120)
    plt.close(fig)

    fig, (ax, ins) = plt.subplots(1, 2, figsize=(10, 4.2), gridspec_kw=dict(width_ratios=[1.4, 1]))
    for k in keys:
        r = groups[k]
        ax.errorbar(r["sigma_s"], r["delta_s"], yerr=None if r["delta_s_err"] is None else r["delta_s_err"], fmt="o",
                    color=col[k], label=f"$\\varphi_g$ = {phi_g_text(k)}")
        if r.get("fit") is not None:
            sg = np.linspace(0, np.max(r["sigma_s"]), 100)
            ax.plot(sg, r["fit"].predict(sg), "-", color=col[k], lw=1)
    if sconf:
        ax2 = ax.twinx()
        for k in keys:
            if "s_conf" in sconf[k]:
                ax2.plot(sconf[k]["sigma"], sconf[k]["s_conf"], "s--", mfc="none", color=col[k])
        ax2.set_ylabel("$s_{conf}$ (squares, from user tables)")
    ax.set(xlabel="shear stress $\\sigma$ (units $k_v/D^3$)", ylabel="$\\Delta s_{Ed}$ per grain",
           title=f"Edwards entropy, $\\varphi_r$ = {p['phi_r']}")
    ax.legend(fontsize=8, loc="lower right")
    nu = np.array([groups[k]["nu"] for k in keys])
    nue = np.array([groups[k]["nu_err"] for k in keys])
    xi = np.array([groups[k]["xi_Ed"] for k in keys])
    xie = np.array([groups[k]["xi_Ed_err"] for k in keys])
    ins.errorbar(nu, xi, xerr=nue, yerr=xie, fmt="o", color="C3", ms=6, label="$\\xi_{Ed}$ (fit, standard error)")
    if all("boot" in groups[k] for k in keys):  # the bootstrap over samples: its 16-84 % range
        b = [groups[k]["boot"][p["phi_r"]] for k in keys]
        lo, hi = (np.array([x[f"xi_Ed_{q}"] for x in b]) for q in ("p16", "p84"))
        ins.errorbar(nu, xi, yerr=np.nan_to_num(np.abs([xi - lo, hi - xi])), fmt="none", ecolor="C1", elinewidth=4,
                     alpha=0.45, label="$\\xi_{Ed}$ bootstrap 16-84 %")
    if sconf:
        ins.errorbar(nu, [sconf[k]["xi"] for k in keys], yerr=[sconf[k]["xi_err"] for k in keys], fmt="s",
                     color="C0", ms=4, label="$\\xi$ ($s_{conf}$)")
    from granshear.analysis.join import xi_holographic

    fin = nu[np.isfinite(nu)]
    lo, hi = (min(1.0, fin.min()), max(3.0, fin.max())) if fin.size else (1.0, 3.0)
    nn = np.linspace(lo, hi, 50)
    ins.plot(nn, xi_holographic(nn), "k-", lw=1, label="$2/(3+\\nu^2/3)$")
    fy = np.concatenate([xi[np.isfinite(xi)], xi_holographic(nn)])
    ins.set_ylim(0, min(6.0, 1.2 * fy.max()) if fy.size else 2.0)  # fits beyond 6 are off the plot (in table)
    ins.set(xlabel="non-linear exponent $\\nu$", ylabel="entropy exponent $\\xi$",
            title="(inset of Fig. 4C) $\\xi_{Ed}(\\nu)$ vs holography")
    ins.legend(fontsize=8)
    fig.tight_layout()
    f2 = out / "fig4c_edwards_entropy.png"
    fig.savefig(f2, dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(1, 3, figsize=(14, 4))
    ns = np.asarray(sorted(set(int(x) for x in p["ns"])))
    for k in keys:
        r = groups[k]
        for j, (e, v) in enumerate(zip(r["eps_dec"], r["var_n"])):
            ax[0].plot(ns, v, "o-", color=col[k], alpha=0.3 + 0.7 * j / max(len(r["var_n"]) - 1, 1), ms=3,
                       label=f"$\\varphi_g$ = {phi_g_text(k)}" if j == 0 else None)
        ax[1].errorbar(r["phi_j"], r["dv2"], yerr=r["dv2_err"], fmt="o", color=col[k],
                       label=f"$\\varphi_g$ = {phi_g_text(k)}")
    allpj = np.concatenate([groups[k]["phi_j"] for k in keys])
    pp = np.linspace(allpj.min() - 2e-3, allpj.max() + 2e-3, 100)
    ax[1].plot(pp, ed.dv2(pp), "k-", lw=1, label="quadratic master curve")
    ax[0].set(xlabel="cluster size $n$", ylabel="$\\langle(V_n - \\langle V_n\\rangle)^2\\rangle$ ($V_g$ = 1)",
              title="volume fluctuations (darker: larger $\\epsilon$)")
    ax[0].axvline(p["n_fit_min"], color="k", ls=":", lw=0.8)
    ax[1].set(xlabel="$\\varphi_j$", ylabel="$\\delta v^2$", title="master curve")
    pr = np.linspace(min(allpj.min(), p["phi_r"]) - 1e-3, allpj.max() + 1e-3, 100)
    pr = pr[pr > p["phi_r"]] if np.any(pr > p["phi_r"]) else pr
    ax[2].plot(pr, ed.inverse_compactivity(pr), "k-")
    ax[2].set(xlabel="$\\varphi_j$", ylabel="$1/\\chi$", title=f"inverse compactivity ($\\chi_r = \\infty$ at "
              f"$\\varphi_r$ = {p['phi_r']})")
    for a in ax[:2]:
        a.legend(fontsize=7)
    fig.tight_layout()
    f3 = out / "figS12_volume_fluctuations.png"
    fig.savefig(f3, dpi=120)
    plt.close(fig)
    return [f1, f2, f3]


if __name__ == "__main__":
    from granshear.workflow import run_scene

    sys.exit(run_scene(main))
