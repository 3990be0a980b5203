"""Scene Fig. S9 (SM "2D nature of simple shear"): distributions of projected contact angles in
the xy, xz and yz planes at eps = 0, 0.05 and 0.1. Shear in the xy plane makes P(theta_xy)
anisotropic while P(theta_xz) and P(theta_yz) stay flat: the rheology is two-dimensional.

Pipeline per sample (resumable): `granshear.pipeline.sample_task` (swap MC at phi_g -> quench to
P0 -> AQS to the largest strain, snapshots at ``strains``), then
`granshear.contacts.contact_angles` (rattlers excluded) on every snapshot; angles are pooled
over samples. Anisotropy: a2 = |<exp(2 i theta)>| with its isotropic noise level 1/sqrt(n) and
the direction phase2 of the strongest alignment.

Presets (--preset; override with --set KEY=VALUE or --config FILE.toml):
  small : N = 128, phi_g = 0.62, 4 samples, d_eps = 5e-3, 12 bins
  paper : N = 8000, phi_g = 0.643, P0 = 1e-2, 8 samples (not stated in the paper), d_eps = 1e-4

Outputs in --out: samples/*.h5, figS9_contact_angles.png, table.csv, summary.json, report.md.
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
    "small": dict(n=128, d=3, phi_g=0.62, p0=1e-2, samples=4, sweeps=2000, strains=[0.0, 0.05, 0.1], step=5e-3,
                  bins=12, dphi0=1e-3, dphi_min=1e-5, dphi_p=1e-4, tol=1e-11),
    "paper": dict(n=8000, d=3, phi_g=0.643, p0=1e-2, samples=8, sweeps=100000, strains=[0.0, 0.05, 0.1], step=1e-4,
                  bins=18, dphi0=1e-4, dphi_min=1e-6, dphi_p=1e-5, tol=1e-11),
}
PLANES = ("xy", "xz", "yz")


def tasks_for(p):
    return [dict(key=f"phig{p['phi_g']:g}_s{s}", n=p["n"], d=p["d"], phi_g=p["phi_g"], sweeps=p["sweeps"], p0=p["p0"],
                 max_strain=max(p["strains"]), step=p["step"], seed=s, tol=p["tol"], dphi0=p["dphi0"],
                 dphi_min=p["dphi_min"], dphi_p=p["dphi_p"], snapshot_strains=sorted(p["strains"]))
            for s in range(p["samples"])]


def estimate_core_seconds(p):
    """`granshear.pipeline.estimate_sample_seconds` per sample (contact analysis: negligible)."""
    from granshear.pipeline import estimate_sample_seconds

    return sum(estimate_sample_seconds({k: v for k, v in t.items() if k != "key"}) for t in tasks_for(p))


def main(argv=None):
    from granshear.contacts import contact_angles
    from granshear.ensemble import run_ensemble
    from granshear.pipeline import sample_task
    from granshear.shear import total_strain
    from granshear.store import Store
    from granshear.workflow import format_cost, prepare_out, resolve_params, scene_parser, write_report

    ap = scene_parser(__doc__, PRESETS, "runs/s9_contact_angles")
    p, args = resolve_params(ap, PRESETS, argv)
    tasks = tasks_for(p)
    workers = 1 if args.serial else (args.workers or os.cpu_count() or 1)
    print(f"s9_contact_angles, preset '{p['preset']}': {len(tasks)} samples, N = {p['n']}, strains {p['strains']}")
    print(format_cost(estimate_core_seconds(p), len(tasks), workers))
    if args.estimate_only:
        return 0
    out = prepare_out(args.out, p)
    t0 = time.perf_counter()
    run_ensemble(sample_task, tasks, out / "samples", serial=args.serial, n_workers=args.workers,
                 scheduler=args.scheduler, run_name="sample")
    print(f"samples done in {time.perf_counter() - t0:.0f} s")
    pooled = {round(float(e), 8): {pl: [] for pl in PLANES} for e in p["strains"]}
    for t in tasks:
        st = Store(out / "samples" / f"{t['key']}.h5", create=False)
        for lab in st.run_packings("shear"):
            if not (lab.startswith("step") or lab == "final"):
                continue
            pk = st.read_run_packing("shear", lab)
            e = round(total_strain(pk), 8)
            if e not in pooled:
                continue
            ca = contact_angles(pk, planes=PLANES, bins=p["bins"])
            for pl in PLANES:
                pooled[e][pl].append(ca[pl].angles)
    rows, hists = [], {}
    edges = np.linspace(0, np.pi, int(p["bins"]) + 1)
    for e, d in sorted(pooled.items()):
        for pl in PLANES:
            th = np.concatenate(d[pl]) if d[pl] else np.zeros(0)
            h = np.histogram(th, bins=edges, density=True)[0] if th.size else np.zeros(len(edges) - 1)
            cnt = np.histogram(th, bins=edges)[0]
            herr = np.sqrt(cnt) / (max(th.size, 1) * np.diff(edges))
            m = np.mean(np.exp(2j * th)) if th.size else 0.0
            hists[(e, pl)] = (h, herr)
            rows.append(dict(strain=e, plane=pl, contacts=int(th.size), a2=float(abs(m)),
                             a2_noise=1 / math.sqrt(max(th.size, 1)), a2_over_noise=float(abs(m) * math.sqrt(th.size)),
                             phase2_deg=float(np.degrees(np.angle(m) / 2)) if th.size else math.nan))
    figs = plot(hists, edges, rows, p, out)
    with open(out / "table.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    lines = []
    for e in sorted(pooled):
        r = {x["plane"]: x for x in rows if x["strain"] == e}
        lines.append(f"eps = {e:g}: a2/noise xy {r['xy']['a2_over_noise']:.1f}, xz {r['xz']['a2_over_noise']:.1f}, "
                     f"yz {r['yz']['a2_over_noise']:.1f}")
    verdict = "; ".join(lines) + " (a2/noise ~ 1-2: isotropic within noise; >> 3: anisotropic)"
    (out / "summary.json").write_text(json.dumps(dict(rows=rows, verdict=verdict), indent=1))
    write_report(out, "Fig. S9 — projected contact angles under simple shear", p, [
        ("Distributions", "P(theta) of the contact normals (rattlers excluded) projected on the xy, xz and yz "
         "planes, pooled over samples, error bars sqrt(count); a2 = |<exp(2 i theta)>| against its isotropic "
         f"noise 1/sqrt(n); phase2 = direction of strongest alignment (in xy: ~135 deg = compressive axis for "
         f"x -> x + eps y). {verdict}", figs, rows)])
    print(verdict)
    print(f"report: {out / 'report.md'}")
    return 0


def plot(hists, edges, rows, p, out: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    es = sorted({k[0] for k in hists})
    fig, ax = plt.subplots(1, len(es), figsize=(4.5 * len(es), 4), squeeze=False, sharey=True)
    mid = 0.5 * (edges[1:] + edges[:-1])
    for a, e in zip(ax[0], es):
        for pl, mk, c in (("xy", "s", "C3"), ("xz", "^", "C0"), ("yz", "o", "C2")):
            h, he = hists[(e, pl)]
            a.errorbar(mid, h, yerr=he, fmt=mk + "-", color=c, ms=5, mfc="none", lw=0.8, label=f"$\\theta_{{{pl}}}$")
        a.axhline(1 / np.pi, color="k", lw=0.6, ls=":")
        a.set(xlabel="projected contact angle $\\theta$ (rad)", title=f"$\\epsilon$ = {e:g}", xlim=(0, np.pi))
        a.set_xticks([0, np.pi / 4, np.pi / 2, 3 * np.pi / 4, np.pi], ["0", "π/4", "π/2", "3π/4", "π"])
    ax[0][0].set_ylabel("$P_\\theta(\\theta)$")
    ax[0][0].legend(fontsize=8)
    fig.suptitle(f"$\\varphi_g$ = {p['phi_g']:g}, $P_0$ = {p['p0']:g}, N = {p['n']}, {p['samples']} samples",
                 fontsize=10)
    fig.tight_layout()
    f = out / "figS9_contact_angles.png"
    fig.savefig(f, dpi=120)
    plt.close(fig)
    return [f]


if __name__ == "__main__":
    from granshear.workflow import run_scene

    sys.exit(run_scene(main))
