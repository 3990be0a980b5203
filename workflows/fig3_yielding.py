"""Scene Fig. 3 (and S7, S8, S14): stress–strain curves for several phi_g at P0 = 1e-2 and 10,
the non-linear exponent nu, the yielding point {eps_Y, sigma_Y}, and Delta eps_Y against
Delta phi_g-hat = (phi_g - phi_MCT)/phi_MCT.

Pipeline per sample (granshear.pipeline.sample_task, resumable): swap MC at phi_g -> quench to
phi_j and P0 -> AQS to max_strain. Samples fan out through Dask (LocalCluster by default,
--scheduler ADDRESS for a running cluster, --serial for none). Killed and started again with the
same --out, finished samples are skipped and unfinished AQS runs resume from their last step.

Presets (--preset; override any key with --set KEY=VALUE or --config FILE.toml):
  small : N = 64, 2 samples x 3 phi_g x 2 P0, coarse strain step, compression to P0 in steps of
          1e-4 (paper 1e-5: 3000 minimisations to reach P0 = 10), one jamming search per (phi_g,
          seed) shared by the two P0 (shared_jamming) -- shows the pipeline
  demo  : N = 256, 3 samples x 3 phi_g x 2 P0, d_eps = 2e-3 (~20 min on 2 cores): the README's run
  local : N = 500, 6 samples per phi_g, phi_g = 0.60 ... 0.64, P0 = 1e-2 and 10, d_eps = 2e-3:
          sized for one 2-core machine in about 2 hours
  central: N = 1000, 8 samples per phi_g, swap MC until >= 3 tau_alpha (F_s) with Z stationary,
          d_eps = 5e-4 at P0 = 1e-2 and 2e-3 at P0 = 10 (issue 17's headline run, many sessions
          on 2 cores; see docs/workflows.md for its measured cost)
  deep  : the central run continued (its 64 samples reused: `granshear restore docs/data/fig3_central
          OUT` first) by sample groups (`groups`): phi_g = 0.65, 0.655 at both P0 (swap MC held to the
          bracketed equilibrium Z, settled-eos-v1), 8 more samples at phi_g = 0.60 and 0.64 near jamming, random starts at
          both P0; 0.60 and random starts near jamming to eps = 0.40; new near-jamming samples keep
          their packing at eps = 0, 0.02, ..., 0.20. Days on 2 cores (--estimate-only)
  paper : N = 8000, 96 samples per phi_g, d_eps = 1e-4 (the paper's Fig. 3): a cluster job

groups (a list of tables, `GROUP_KEYS`): samples beside the grid phi_g x p0 x samples, each group
with its phi_g ("none": random starts), p0 and seeds [first, stop], and optionally its own sweeps,
max_sweeps, max_strain, step, snapshot_strains, shared_jamming, phi_start. The grid's tasks do not
change, so a run folder of the grid alone is continued by adding groups (params.json records the
extension); groups may only be added at the end of the list.

Outputs in --out: prep/*.h5 (one swap-MC preparation per (phi_g, seed); with shared_jamming also
its quench's jamming search), samples/*.h5 (one store per sample), fig3a_stress_strain.png,
fig3b_yield_vs_nu.png, fig3c_delta_eps_Y.png, fig3d_pressure_strain.png, fig3e_nu_fit_window.png,
figS7_nu_vs_x.png, figS8_c_dependence.png, table.csv (one row per (P0, phi_g); random starts
phi_g = none), table_long.csv (only where a group's samples end at different strains: those that
reach further, alone), summary.json, report.md.
"""
from __future__ import annotations

import csv
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from granshear.runstatus import group_order, phi_g_order, phi_g_text

#: tau_alpha (sweeps) of swap MC at N = 1000 with restricted swaps (window 0.2), for the deep
#: preset's chain bounds and cost: the settled-v2 chains of benchmarks/bench_swapmc_deep.py at
#: 0.60-0.655 (benchmarks/results/swapmc_eos.md: medians after Z settled; 0.64: 4.4-8.3e5 over five
#: chains, 0.65: 0.9-1.4e6 over four, 0.655: 0.5-1.4e6 per chunk over the four chains of its bracket,
#: median ~1e6: no growth from 0.65 beyond the chunk-to-chunk scatter)
TAU_ALPHA_N1000 = {0.60: 1.8e4, 0.62: 8.5e4, 0.63: 1.67e5, 0.64: 5.1e5, 0.65: 1.2e6, 0.655: 1.0e6}
#: the sweeps a chain from below takes to pass settled-eos-v1, in tau_alpha of its phi, first chunk
#: included (swapmc_eos.md: 13-60 over seven trajectories at 0.64-0.655, from the grown state or
#: the compression ladder)
EOS_TAU = (13.0, 60.0)
#: the phi_g whose tau_alpha above is not measured in equilibrium (the estimate says so): none now
TAU_ALPHA_GUESSED = ()
#: a settled-v2 chain's sweeps beyond its first chunk, in tau_alpha (docs/swapmc.md, "Equilibrium
#: Z and tau_alpha at depth"): the settled window of >= 3 chunks of 3 tau_alpha, plus 0 (a chain
#: settled from its first chunk on) to 10 (one aging that long from the grown state) of settling
SETTLED_TAU = (9.0, 19.0)
#: the same for a chain on the compression ladder (ladder_from), which starts near equilibrium: the
#: settled window, plus 0-3 tau_alpha of settling (measured at 0.64: docs/swapmc.md)
SETTLED_TAU_LADDER = (9.0, 12.0)
#: the strains at which the deep preset's new near-jamming samples keep their packing (Fig. 4)
DEEP_SNAPSHOTS = [0.0, 0.02, 0.04, 0.06, 0.08, 0.1, 0.12, 0.14, 0.16, 0.18, 0.2]

# NOTE: phi_MCT ~ 0.594 for this polydisperse hard-sphere model (Berthier, Coslovich, Ninarello,
# Ozawa, PRL 116, 238002 (2016)); a parameter, change it with --set phi_mct=...
PRESETS = {
    "small": dict(n=64, d=3, phi_g=[0.55, 0.60, 0.62], p0=[1e-2, 10.0], samples=2, sweeps=2000, max_strain=0.3,
                  step=2e-3, phi_mct=0.594, eps_min=1e-2, x=0.9, c=0.98, dphi0=1e-3, dphi_min=1e-5, dphi_p=1e-4,
                  tol=1e-11, max_step=0.0, aqs_minimizer=None,
                  aqs_maxiter=1_000_000, quench_maxiter=1_000_000, shared_jamming=True),
    # demo: swap_window = 0.2 (restricted swaps, same equilibrium, ~2x faster relaxation; docs/swapmc.md)
    "demo": dict(n=256, d=3, phi_g=[0.58, 0.61, 0.63], p0=[1e-2, 10.0], samples=3, sweeps=300000, swap_window=0.2,
                 max_strain=0.2, step=2e-3, phi_mct=0.594, eps_min=1e-2, x=0.9, c=0.98, dphi0=1e-4, dphi_min=1e-6,
                 dphi_p=1e-4, tol=1e-11, max_step=0.0, aqs_minimizer=None,
                 aqs_maxiter=1_000_000, quench_maxiter=1_000_000),
    # local: N = 1000 (the 'central' preset) costs far more than 2 hours, so the 2-hour preset uses
    # N = 500 and d_eps = 2e-3; 6 samples per point (8 measured at ~2.5 h: one N = 500 sample at
    # P0 = 1e-2 takes ~7 min on a loaded core, 70 % of it AQS). The fidelity atlas finds d_eps =
    # 2e-3 within one standard error of the paper's 1e-4 for the curve, nu, sigma_peak and the
    # peak strain at both P0, but near jamming the paper's peak fit then fails (raw maximum).
    # Swap MC as 'central' (min_tau = 3: >= 3 tau_alpha from F_s and a stationary Z per
    # preparation; ~0.5 core-hours more than the former fixed 3e5 sweeps, which covered < 1-2
    # tau_alpha at 0.64: the README's local run, `--set min_tau=none --set sweeps=300000`)
    "local": dict(n=500, d=3, phi_g=[0.60, 0.62, 0.63, 0.64], p0=[1e-2, 10.0], samples=6,
                  sweeps=[30000, 140000, 500000, 1600000], min_tau=3.0, swap_window=0.2, max_strain=0.25,
                  step=2e-3, phi_mct=0.594, eps_min=1e-2, x=0.9, c=0.98, dphi0=1e-4,
                  dphi_min=1e-6, dphi_p=1e-4, tol=1e-11, max_step=0.0, aqs_minimizer=None,
                  aqs_maxiter=1_000_000, quench_maxiter=1_000_000),
    # central: the headline run of issue 17 (N = 1000, 8 samples per point), longer than a session
    # on 2 cores and resumable. Swap MC: min_tau = 3, i.e. every preparation runs in chunks until
    # it covers >= 3 tau_alpha measured from its own F_s AND its Z is stationary over the last two
    # chunks (the aging caveat of docs/swapmc.md); the first chunk's sweeps per phi_g are ~2 tau_alpha
    # at N = 1000 (tau_alpha ~ 1.4e4, 6.2e4 sweeps at 0.60, 0.62, docs/swapmc.md; 0.63, 0.64
    # extrapolated x3.5 per 0.01), the chain tops them up. AQS step per P0 from the fidelity atlas
    # (docs/aqs_fidelity.md, N = 128, 12 samples per P0, eps <= 0.2): 5e-4 near jamming, the
    # cheapest step within one standard error of the paper's 1e-4 for every observable *with the
    # paper's peak fit working* (at 1e-3 and 2e-3 the peak window holds too few points and eps_Y
    # falls back to the raw maximum); 2e-3 at P0 = 10, where it is within 1 SE for every
    # observable, fit included, at 5-6 % of the reference's wall time
    "central": dict(n=1000, d=3, phi_g=[0.60, 0.62, 0.63, 0.64], p0=[1e-2, 10.0], samples=8,
                    sweeps=[30000, 140000, 500000, 1600000], min_tau=3.0, swap_window=0.2, max_strain=0.25,
                    step=[5e-4, 2e-3], phi_mct=0.594, eps_min=1e-2, x=0.9, c=0.98, dphi0=1e-4, dphi_min=1e-6,
                    dphi_p=1e-4, tol=1e-11, max_step=0.0, aqs_minimizer=None,
                    aqs_maxiter=1_000_000, quench_maxiter=1_000_000),
    # deep: the central run continued (its grid and every per-sample key as `central`, so its 64
    # finished samples are the same tasks and are read back: restore docs/data/fig3_central into
    # --out first), and `groups`: the deepest states (0.65, 0.655), 8 more samples at the ends of
    # the central range near jamming, random starts (no swap MC) as the least annealed state.
    # New near-jamming samples keep their packing at eps = 0, 0.02, ..., 0.20 (Fig. 4), share one
    # jamming search per (phi_g, seed) between the P0 values, and run to 0.40 where the central
    # average curve had no peak by 0.25 (0.60; random starts). Swap MC of the new preparations:
    # the settled-v2 rule (pipeline.EQ_RULE), first chunk ~2 tau_alpha, max_sweeps 40 tau_alpha
    # of `TAU_ALPHA_N1000` (chains that are cut off are refused, never used); the 0.65 and 0.655
    # chains climb the compression ladder (ladder_from: each starts from the equilibrated chain of
    # the same seed one rung below, compressed -- 0.64's are the central run's -- instead of ageing
    # out of the grown state for 1e7-1e8 sweeps; docs/swapmc.md, "Compression ladder"). The 8 new
    # 0.64 preparations are judged by settled-eos-v1 (Z within the bracketed Z_eq(0.64) = 33.40 +-
    # 0.19: docs/swapmc.md, "Bracketing"; the central run's 0.64 ones, seeds 0-7, end 0.5-1.5 above
    # it); so are the 0.65 and 0.655 ones (Z_eq = 36.89 +- 0.17 and 39.47 +- 0.18; their first
    # settled-v2 preparations, seed 0, stay in prep/ unused, `group_unused`). The 0.65 and 0.655
    # preparations of seeds 1-7 are the states of one chain each (chain_spacing = 3 tau_alpha from
    # the seed before; seed 0 the independent ladder chain): certified at 0.64 against 4
    # independent settled-eos-v1 preparations (phi_j -0.84, Z -0.18 combined SE; every link F_s <
    # 0.18; 6x fewer sweeps per state: benchmarks/bench_chain_preparations.py, docs/swapmc.md).
    # max_sweeps at 0.65: 1e8 (was 6e7, a budget: the seed-0 ladder chain had run 4.6e7 sweeps with
    # its windows at Z = 37.3-37.4, still 2-3 sigma above Z_eq = 36.89 +- 0.17, 2026-12-25).
    # aqs_maxiter: the budget the central run finished with (a budget, not identity)
    "deep": dict(n=1000, d=3, phi_g=[0.60, 0.62, 0.63, 0.64], p0=[1e-2, 10.0], samples=8,
                 sweeps=[30000, 140000, 500000, 1600000], min_tau=3.0, swap_window=0.2, max_strain=0.25,
                 step=[5e-4, 2e-3], phi_mct=0.594, eps_min=1e-2, x=0.9, c=0.98, dphi0=1e-4, dphi_min=1e-6,
                 dphi_p=1e-4, tol=1e-11, max_step=0.0, aqs_minimizer=None, aqs_maxiter=10_000_000,
                 quench_maxiter=1_000_000,
                 groups=[dict(phi_g=[0.65, 0.655], p0=[1e-2], seeds=[0, 8], sweeps=[4_000_000, 7_000_000],
                              max_sweeps=[100_000_000, 120_000_000], ladder_from=[0.64, 0.65],
                              snapshot_strains=DEEP_SNAPSHOTS, shared_jamming=True, eq_rule="settled-eos-v1",
                              chain_spacing=3.0),
                         dict(phi_g=[0.65, 0.655], p0=[10.0], seeds=[0, 8], sweeps=[4_000_000, 7_000_000],
                              max_sweeps=[100_000_000, 120_000_000], ladder_from=[0.64, 0.65], shared_jamming=True,
                              eq_rule="settled-eos-v1", chain_spacing=3.0),
                         dict(phi_g=[0.60], p0=[1e-2], seeds=[8, 16], max_sweeps=[520_000], max_strain=0.40,
                              snapshot_strains=DEEP_SNAPSHOTS, shared_jamming=True),
                         dict(phi_g=[0.64], p0=[1e-2], seeds=[8, 16], max_sweeps=[30_000_000],
                              snapshot_strains=DEEP_SNAPSHOTS, shared_jamming=True, eq_rule="settled-eos-v1"),
                         dict(phi_g="none", p0=[1e-2], seeds=[0, 8], max_strain=0.40, snapshot_strains=DEEP_SNAPSHOTS,
                              shared_jamming=True),
                         dict(phi_g="none", p0=[10.0], seeds=[0, 8], shared_jamming=True)]),
    # reference: the N = 8000 near-jamming states Fig. 4's volume fluctuations are checked on (issue 31,
    # item 3: Var(V_n) up to the paper's n >= 1500, which N = 1000 cannot reach): one sample each of a
    # random start, sheared to 0.2 with its packing kept at eps = 0, 0.1, 0.2, and of phi_g = 0.60 and
    # 0.62 (swap MC by the central run's rule), sheared only to 0.02 -- their eps = 0 packings are
    # the references. Steps and tolerances as `central`; N = 8000 costs ~8-20x an N = 1000 sample
    # per step (run it with --only to take the quenches first; `--estimate-only` states the cost).
    # Checkpoints: the quench every 50 minimisations (~1 s each at N = 8000 far from jamming, minutes
    # to an hour near phi_j: docs/reliability.md), the AQS every 5 steps. quench_maxiter = 1e7:
    # near phi_j one FIRE minimisation of the random start ran out of 1e6 iterations (mean residual
    # force 2.6e-7 vs 1e-11, ~1 h at ~3.5 ms per iteration): a budget, not identity, so the stored
    # search resumes from its last checkpoint with it
    "reference": dict(n=8000, d=3, phi_g=[0.60, 0.62], p0=[1e-2], samples=1, sweeps=[30000, 140000], min_tau=3.0,
                      swap_window=0.2, max_strain=0.02, step=[5e-4], phi_mct=0.594, eps_min=1e-2, x=0.9, c=0.98,
                      dphi0=1e-4, dphi_min=1e-6, dphi_p=1e-4, tol=1e-11, max_step=0.0, aqs_minimizer=None,
                      aqs_maxiter=10_000_000, quench_maxiter=10_000_000, shared_jamming=True,
                      quench_checkpoint_every=50, checkpoint_every=5,
                      groups=[dict(phi_g="none", p0=[1e-2], seeds=[0, 1], max_strain=0.2,
                                   snapshot_strains=[0.0, 0.1, 0.2], shared_jamming=True)]),
    "paper": dict(n=8000, d=3, phi_g=[0.598, 0.61, 0.62, 0.63, 0.643, 0.655], p0=[1e-2, 10.0], samples=96,
                  sweeps=100000, max_strain=0.5, step=1e-4, phi_mct=0.594, eps_min=1e-2, x=0.9, c=0.98, dphi0=1e-4,
                  dphi_min=1e-6, dphi_p=1e-5, tol=1e-11, max_step=0.0, aqs_minimizer=None,
                  aqs_maxiter=1_000_000, quench_maxiter=1_000_000, checkpoint_every=5, quench_checkpoint_every=50),
}


def estimate_core_seconds(p: dict) -> float:
    """Sum of `granshear.pipeline.estimate_sample_seconds` over the preset's samples plus one
    swap-MC preparation per (phi_g, seed), shared by the P0 values (a cost model fitted to runs
    made here; see its NOTE)."""
    from granshear.pipeline import estimate_prep_seconds

    tasks = tasks_for(p)
    preps = {prep_key(t): t for t in tasks}
    return (sum(shared_sample_seconds(t) for t in tasks)
            + sum(estimate_prep_seconds({k: v for k, v in t.items() if k != "key"}) for t in preps.values()))


def tau_alpha_guess(phi_g: float) -> float:
    """`TAU_ALPHA_N1000` interpolated in log tau_alpha (linear in phi_g; the ends' slopes beyond)."""
    ks = sorted(TAU_ALPHA_N1000)
    lt = np.log([TAU_ALPHA_N1000[k] for k in ks])
    i = int(np.clip(np.searchsorted(ks, phi_g) - 1, 0, len(ks) - 2))
    return float(np.exp(lt[i] + (phi_g - ks[i]) * (lt[i + 1] - lt[i]) / (ks[i + 1] - ks[i])))


def settled_prep_sweeps(t: dict) -> tuple:
    """(low, high) sweeps of a new min_tau preparation of task ``t`` under the settled-v2 rule
    (`granshear.pipeline.EQ_RULE`): its first chunk with tuning (1.2 sweeps), then `SETTLED_TAU`
    (on the compression ladder `SETTLED_TAU_LADDER`) tau_alpha of `tau_alpha_guess`; under
    ``eq_rule = 'settled-eos-v1'`` `EOS_TAU` tau_alpha in all (at least the first chunk); each at
    most its max_sweeps (default 8 sweeps)."""
    from granshear.pipeline import MAX_SWEEPS_FACTOR

    top = t.get("max_sweeps") or MAX_SWEEPS_FACTOR * t["sweeps"]
    tau = tau_alpha_guess(t["phi_g"])
    if t.get("chain_spacing") is not None:  # (a chain's next state: one run of chain_spacing tau_alpha)
        return (t["chain_spacing"] * tau,) * 2
    if t.get("eq_rule") == "settled-eos-v1":
        return tuple(min(top, max(1.2 * t["sweeps"], k * tau)) for k in EOS_TAU)
    taus = SETTLED_TAU_LADDER if t.get("ladder_from") is not None else SETTLED_TAU
    return tuple(min(top, 1.2 * t["sweeps"] + k * tau) for k in taus)


def group_estimate(p: dict, out=None) -> dict:
    """The cost of the work a preset with ``groups`` leaves to do: samples whose store in ``out``
    is finished cost nothing, nor, for the estimate's purpose, do the grid's (the run it continues,
    restored from its archive: ``grid_missing`` counts those not in ``out``, ``grid_missing_hours``
    what they would cost by the model). Per (P0, phi_g) ``groups`` rows (samples, new, to do,
    max_strain, step, quench + AQS core-hours of those to do); per phi_g ``preparations`` rows
    (chains and jamming searches to make: swap MC by the settled-v2 rule as (low, high) core-hours,
    `settled_prep_sweeps`; `granshear.pipeline.estimate_prep_seconds` for a chain of fixed sweeps);
    totals ``low_hours``, ``high_hours``; ``longest_prep`` and ``longest_sample`` (core-hours of
    one task: the calendar time's floor on many workers)."""
    from granshear.ensemble import sample_is_complete
    from granshear.pipeline import estimate_prep_seconds, swap_seconds_per_particle_sweep

    tasks = tasks_for(p)
    grid = {t["key"] for t in tasks_for(dict(p, groups=[]))}
    done = set()
    if out is not None and (Path(out) / "samples").is_dir():
        done = {t["key"] for t in tasks if sample_is_complete(Path(out) / "samples" / f"{t['key']}.h5", "sample")}
    todo = [t for t in tasks if t["key"] not in done and t["key"] not in grid]
    missing = [t for t in tasks if t["key"] in grid and t["key"] not in done]
    groups = {}
    for t in tasks:
        g = groups.setdefault((t["p0"], t["phi_g"]), dict(p0=t["p0"], phi_g=t["phi_g"], samples=0, grid=0, done=0,
                                                         todo=0, hours=0.0, max_strain=set(), step=t["step"]))
        g["samples"] += 1
        g["grid"] += t["key"] in grid
        g["done"] += t["key"] in done
        g["max_strain"].add(t["max_strain"])
        if t in todo:
            g["todo"] += 1
            g["hours"] += shared_sample_seconds(t) / 3600
    preps = {}
    for t in todo:
        if t["phi_g"] is None and not t.get("shared_jamming"):
            continue
        preps.setdefault(prep_key(t), {k: v for k, v in t.items() if k != "key"})
    if out is not None:
        preps = {k: t for k, t in preps.items() if not sample_is_complete(Path(out) / "prep" / f"{k}.h5", "sample")}
    per_phi = {}
    for t in preps.values():
        r = per_phi.setdefault(t["phi_g"], dict(phi_g=t["phi_g"], chains=0, searches=0, sweeps=[0.0, 0.0],
                                               swap_hours=[0.0, 0.0], search_hours=0.0, longest=0.0))
        search = (estimate_prep_seconds(t) - estimate_prep_seconds(dict(t, shared_jamming=None))) / 3600
        r["searches"] += bool(t.get("shared_jamming"))
        r["search_hours"] += search
        swap = (0.0, 0.0)
        if t["phi_g"] is not None:
            r["chains"] += 1
            if t.get("min_tau") is not None:
                sw = settled_prep_sweeps(t)
                swap = tuple(x * swap_seconds_per_particle_sweep(t["phi_g"]) * t["n"] / 3600 for x in sw)
                r["sweeps"] = [r["sweeps"][0] + sw[0], r["sweeps"][1] + sw[1]]
            else:
                swap = (estimate_prep_seconds(dict(t, shared_jamming=None)) / 3600,) * 2
        r["swap_hours"] = [r["swap_hours"][0] + swap[0], r["swap_hours"][1] + swap[1]]
        r["longest"] = max(r["longest"], swap[1] + search)
    rows = [dict(g, max_strain=sorted(g["max_strain"]))
            for _, g in sorted(groups.items(), key=lambda kv: group_order(kv[0]))]
    prows = [per_phi[k] for k in sorted(per_phi, key=phi_g_order)]
    samples_h = sum(r["hours"] for r in rows)
    prep_lo = sum(r["swap_hours"][0] + r["search_hours"] for r in prows)
    prep_hi = sum(r["swap_hours"][1] + r["search_hours"] for r in prows)
    return dict(groups=rows, preparations=prows, samples=len(tasks), todo=len(todo), done=len(done),
                grid=len(grid), grid_missing=len(missing),
                grid_missing_hours=sum(shared_sample_seconds(t) for t in missing) / 3600,
                sample_hours=samples_h, prep_hours=(prep_lo, prep_hi), low_hours=samples_h + prep_lo,
                high_hours=samples_h + prep_hi, longest_prep=max([r["longest"] for r in prows], default=0.0),
                longest_sample=max([shared_sample_seconds(t) / 3600 for t in todo], default=0.0))


def calendar_hours(e: dict, workers: int, high: bool = False) -> float:
    """Calendar hours of `group_estimate` ``e`` on ``workers`` busy workers: the preparations first
    (prep/: every chain and search before any sample, `with_shared_preps`), then the samples; each
    stage at least as long as its longest task."""
    prep = e["prep_hours"][1 if high else 0]
    return max(prep / workers, e["longest_prep"]) + max(e["sample_hours"] / workers, e["longest_sample"])


def format_group_estimate(e: dict, workers: int) -> str:
    """`group_estimate` as the scene prints it with --estimate-only."""
    from granshear.pipeline import EQ_RULE

    def pg(v):
        return "none" if v is None else f"{v:g}"

    lines = [f"{e['samples']} samples: {e['grid']} of the grid (the run this one continues: restore its archive "
             f"into --out, `granshear restore`; {e['grid'] - e['grid_missing']} finished there now), "
             f"{e['todo']} to make" + (f", {e['done'] - (e['grid'] - e['grid_missing'])} of the groups' finished"
                                       if e["done"] > e["grid"] - e["grid_missing"] else "")]
    if e["grid_missing"]:
        lines.append(f"  (the grid's {e['grid_missing']} samples missing from --out would cost "
                     f"~{e['grid_missing_hours']:.0f} core-hours more if made again instead of restored)")
    lines.append("per group: samples (of the grid / to make), strain, step; quench + AQS core-hours of the samples "
                 "to make (the pipeline's cost table: random starts and eps > 0.25 costed as the central run's "
                 "near-jamming steps, not measured):")
    for g in e["groups"]:
        lines.append(f"  P0 = {g['p0']:g}, phi_g = {pg(g['phi_g'])}: {g['samples']} ({g['grid']} / {g['todo']}), to "
                     f"{'/'.join(f'{x:g}' for x in g['max_strain'])} in steps of {g['step']:g}: "
                     f"{g['hours']:.1f} core-h")
    lines.append(f"preparations to make (prep/, one per (phi_g, seed), shared by its P0 values): swap MC by the "
                 f"{EQ_RULE} rule, first chunk + {SETTLED_TAU[0]:g}-{SETTLED_TAU[1]:g} tau_alpha (TAU_ALPHA_N1000; "
                 f"{SETTLED_TAU_LADDER[0]:g}-{SETTLED_TAU_LADDER[1]:g} on the compression ladder; by settled-eos-v1 "
                 f"{EOS_TAU[0]:g}-{EOS_TAU[1]:g} tau_alpha in all) at the measured cost per particle-sweep "
                 "(pipeline.SWAP_SECONDS_PER_PARTICLE_SWEEP), and the jamming searches:")
    for r in e["preparations"]:
        if r["phi_g"] is None:
            lines.append(f"  random starts: {r['searches']} jamming searches, {r['search_hours']:.1f} core-h")
            continue
        tau = tau_alpha_guess(r["phi_g"])
        low = (" (a lower bound: tau_alpha there is measured on chains still aging)"
               if any(abs(r["phi_g"] - x) < 1e-9 for x in TAU_ALPHA_GUESSED) else "")
        sw = [x / max(r["chains"], 1) for x in r["sweeps"]]
        lines.append(f"  phi_g = {r['phi_g']:g}: {r['chains']} chains, tau_alpha ~ {tau:.2g} sweeps, "
                     f"{sw[0]:.2g}-{sw[1]:.2g} sweeps each: swap MC {r['swap_hours'][0]:.1f}-{r['swap_hours'][1]:.1f} "
                     f"core-h{low}; {r['searches']} jamming searches {r['search_hours']:.1f} core-h")
    lo, hi = e["prep_hours"]
    lines.append(f"new work: {e['low_hours']:.0f}-{e['high_hours']:.0f} core-hours (preparations {lo:.0f}-{hi:.0f}, "
                 f"samples {e['sample_hours']:.0f}); calendar time "
                 + ", ".join(f"{calendar_hours(e, w) / 24:.1f}-{calendar_hours(e, w, True) / 24:.1f} days on {w} "
                             "workers" for w in sorted({2, workers}))
                 + f" (the preparations first, then the samples; the longest chain {e['longest_prep']:.1f} core-h, "
                   f"the longest sample {e['longest_sample']:.1f})")
    return "\n".join(lines)


def shared_sample_seconds(t: dict) -> float:
    """`granshear.pipeline.estimate_sample_seconds` of task ``t`` without its (shared) swap MC."""
    from granshear.pipeline import estimate_sample_seconds

    return estimate_sample_seconds(dict({k: v for k, v in t.items() if k != "key"}, prep="shared"))


def prep_key(t: dict) -> str:
    """Name of the preparation a sample starts from (shared by its P0 values): its swap MC (and,
    with ``shared_jamming``, its quench's jamming search), or a random start's search alone."""
    if t["phi_g"] is None:
        return f"prep_random_s{t['seed']}"
    # (a chain judged by the bracketed-EOS rule is another preparation than the settled-v2 one; a
    # state of one chain, chain_spacing, another than an independent preparation)
    return (f"prep_phig{t['phi_g']:g}_s{t['seed']}" + ("_eos" if t.get("eq_rule") == "settled-eos-v1" else "")
            + ("_chain" if t.get("chain_spacing") is not None else ""))


def rung_below(t: dict, exists) -> str:
    """The prep key of the rung a ladder preparation ``t`` starts from: the preparation at
    (ladder_from, seed) with the same eq_rule where ``exists(key)`` (this run makes it or holds it
    finished), else the one without eq_rule."""
    same = prep_key(dict(phi_g=t["ladder_from"], seed=t["seed"], eq_rule=t.get("eq_rule")))
    plain = prep_key(dict(phi_g=t["ladder_from"], seed=t["seed"]))
    return same if same == plain or exists(same) else plain


def chain_before(t: dict, exists) -> str:
    """The prep key of the state a chain preparation ``t`` (``chain_spacing``) continues, that of
    the seed before at the same phi_g and eq_rule: the chain's previous state where ``exists(key)``
    (this run makes it or holds it finished), else the chain's first, independent preparation."""
    prev = dict(t, seed=t["seed"] - 1)
    member = prep_key(prev)
    return member if exists(member) else prep_key(dict(prev, chain_spacing=None))


def depends_on(t: dict, exists):
    """The prep key a preparation of task ``t`` starts from, or None: a ladder rung's
    (`rung_below`) or a chain's previous state (`chain_before`)."""
    if t.get("chain_spacing") is not None:
        return chain_before(t, exists)
    if t.get("ladder_from") is not None:
        return rung_below(t, exists)
    return None


def with_shared_preps(tasks: list, out: Path, run) -> list:
    """Run (or reuse) one swap-MC preparation per (phi_g, seed) into ``out/prep/`` for the
    samples not finished yet, and point their tasks at it (task key ``prep``): the P0 = 1e-2 and
    P0 = 10 samples of one (phi_g, seed) start from the same state without repeating the chain.
    Tasks with ``shared_jamming`` get their quench's jamming search made there too, once (random
    starts: the search alone), before any sample runs, so two samples never both make it.
    Ladder preparations (``ladder_from``) start from the preparation of the rung below (same
    seed, key ``ladder_prep``): made in stages, a rung after the one it starts from; a rung below
    that is neither to be made nor finished in ``out/prep/`` is made too (from any task of this run
    at that phi_g and seed), else SystemExit names it.
    ``run(fn, tasks, out_dir, run_name)`` fans out (the scene's ensemble)."""
    from granshear.ensemble import sample_is_complete
    from granshear.pipeline import PREP_KEYS, SEARCH_KEYS, prepare_task

    def spec(t):
        keys = PREP_KEYS + (SEARCH_KEYS if t.get("shared_jamming") else ())
        return dict({k: t[k] for k in keys if k in t}, key=prep_key(t))

    def below(t):  # (the prep key of the rung or chain state a preparation starts from; None: none)
        return depends_on(t, lambda k: k in by_key or sample_is_complete(out / "prep" / f"{k}.h5", "sample"))

    def where(t):  # (the location key of what it starts from)
        k = below(t)
        if k is None:
            return {}
        return {"chain_prev" if t.get("chain_spacing") is not None else "ladder_prep": str(out / "prep" / f"{k}.h5")}

    todo = {}
    for t in tasks:
        if ((t.get("phi_g") is not None or t.get("shared_jamming"))
                and not sample_is_complete(out / "samples" / f"{t['key']}.h5", "sample")):
            todo.setdefault(prep_key(t), spec(t))
    by_key = {}
    for t in tasks:
        if t.get("phi_g") is not None:
            by_key.setdefault(prep_key(t), t)
    grow_more = True
    while grow_more:  # (rungs below that are neither to be made nor made: made too)
        grow_more = False
        for v in list(todo.values()):
            if below(v) is None or below(v) in todo or \
                    sample_is_complete(out / "prep" / f"{below(v)}.h5", "sample"):
                continue
            if below(v) not in by_key:
                how = (f"chain_spacing = {v['chain_spacing']}: the chain's first preparation, or its state before "
                       "this one, prep_..._chain" if v.get("chain_spacing") is not None
                       else f"ladder_from = {v['ladder_from']}")
                raise SystemExit(f"error: preparation {v['key']} starts from {below(v)} ({how}), which no sample of "
                                 f"this run makes and {out / 'prep'} does not hold finished")
            todo[below(v)] = spec(by_key[below(v)])
            grow_more = True
    for v in todo.values():
        v.update(where(v))
    left = dict(todo)
    while left:  # (stages: a rung after the one below it, a chain's state after the one before)
        ready = [v for v in left.values() if below(v) is None or below(v) not in left]
        if not ready:
            raise SystemExit(f"error: the ladder preparations {sorted(left)} start from each other in a cycle")
        run(prepare_task, ready, out / "prep", "sample")
        for v in ready:
            del left[v["key"]]
    return [dict(t, prep=str(out / "prep" / f"{prep_key(t)}.h5"), **where(t)) if prep_key(t) in todo else t
            for t in tasks]


def _is_rung_of(t: dict, tasks: list, chosen: set) -> bool:
    """True if task ``t``'s preparation is one (at any depth) that one in ``chosen`` starts from:
    a ladder rung below it or a chain's earlier state (`depends_on`)."""
    below, keys = {}, {prep_key(u) for u in tasks if u.get("phi_g") is not None}
    for u in tasks:
        k = depends_on(u, keys.__contains__) if u.get("phi_g") is not None else None
        if k is not None:
            below[prep_key(u)] = k
    need, todo = set(), list(chosen)
    while todo:
        k = below.get(todo.pop())
        if k is not None and k not in need:
            need.add(k)
            todo.append(k)
    return prep_key(t) in need


def group_unused(out, p: dict):
    """`granshear.workflow.prepare_out`'s ``unused`` for this scene: entry ``i`` of the stored
    ``groups`` may be redefined if none of its samples has a store in ``out`` (finished or not)
    and none of its stored preparations (swap MC, jamming search) is one the new definition would
    use under other parameters: e.g. a group given ``eq_rule`` (preparations ``..._eos``) after
    its settled-v2 chains were made -- those stay in ``prep/``, unused -- or given
    ``chain_spacing`` after its first seed's preparation was made: that one is the same
    preparation in both (the same `prep_identity`) and is kept.
    Nothing stored is read under other parameters."""
    import functools

    out = Path(out)

    @functools.cache
    def grid() -> frozenset:  # (the grid's sample keys, made on the first call: most runs never ask)
        return frozenset(t["key"] for t in tasks_for(dict(p, groups=[])))

    def entry_tasks(entry):
        return [t for t in tasks_for(dict(p, groups=[entry])) if t["key"] not in grid()]

    def stored(sub, name) -> bool:
        return any(out.glob(f"{sub}/{name}.h5*"))

    def unused(key, i, old, new) -> bool:
        if key != "groups" or not isinstance(old, dict) or not isinstance(new, dict):
            return False
        try:
            ts_old, ts_new = entry_tasks(old), entry_tasks(new)
        except (ValueError, KeyError, TypeError):  # (an entry this code cannot read: keep it fixed)
            return False
        a, b = ({prep_key(t): prep_identity(t) for t in ts} for ts in (ts_old, ts_new))
        changed = {k for k in set(a) & set(b) if a[k] != b[k]}
        return (not any(stored("samples", t["key"]) for t in ts_old)
                and not any(stored("prep", k) for k in changed))

    return unused


def tasks_for(p: dict) -> list:
    """One task of `granshear.pipeline.sample_task` per (P0, phi_g, seed); ``max_step`` > 0 =
    event-resolved adaptive AQS steps between ``step`` and it (0: the paper's fixed steps)."""
    from granshear.workflow import per_item, sweeps_per_phi_g

    sweeps = sweeps_per_phi_g(p)
    steps = per_item(p, "step", "p0")  # (one step, or one per P0: the atlas certifies different ones)
    # aqs_minimizer: None = the paper's FIRE, or a name of MINIMIZERS, one for all P0 or one per P0
    # (e.g. ["plbfgs", null]: docs/minimisers.md finds it 2.7-3.8x faster near jamming at N = 1000,
    # slower at P0 = 10); recorded on a sample only when set
    mins = per_item(dict(p, aqs_minimizer=p.get("aqs_minimizer")), "aqs_minimizer", "p0")
    # NOTE: "fire" resolves to exactly the default FireParams, so it is the unset value (TOML
    # and --set have no null: ["plbfgs", "fire"] is how one P0 keeps the paper's FIRE), and its
    # samples are the same tasks as a run without aqs_minimizer (their stores can be shared)
    mins = {k: (None if v == "fire" else v) for k, v in mins.items()}
    adaptive = {} if not p.get("max_step") else dict(max_step=p["max_step"])
    if adaptive and not all(st <= p["max_step"] <= p["max_strain"] for st in steps.values()):
        raise SystemExit(f"error: max_step ({p['max_step']:g}) must lie between step ({p['step']}) and "
                         f"max_strain ({p['max_strain']:g}), or be 0 for fixed steps")
    # min_tau > 0: each preparation runs swap MC in chunks (the first `sweeps` long) until it
    # covers min_tau tau_alpha measured from F_s and its Z is stationary (pipeline.sample_task)
    chain = {} if not p.get("min_tau") else dict(min_tau=float(p["min_tau"]))
    # aqs_maxiter: the AQS FIRE's iteration budget per step, a budget, not physics (pipeline's
    # BUDGET_KEYS): raise it (--set aqs_maxiter=10000000) to resume a run whose sample stopped on
    # "the iteration budget maxiter = ... was used up"; carried by a task only when it is not
    # FireParams' default, so the tasks (and stores) of runs made before are unchanged
    from granshear.lammps_runtime import FireParams

    budget = ({} if p.get("aqs_maxiter", FireParams.maxiter) == FireParams.maxiter
              else dict(aqs_maxiter=int(p["aqs_maxiter"])))
    # quench_maxiter: the same for every FIRE minimisation of the quench and its jamming search
    # (--set quench_maxiter=10000000 resumes a quench or search that stopped on one that ran out)
    if p.get("quench_maxiter", FireParams.maxiter) != FireParams.maxiter:
        budget["quench_maxiter"] = int(p["quench_maxiter"])
    # checkpoint_every: AQS steps between checkpoints (part of a shear's identity; only the presets
    # that name it carry it, so the tasks of the runs made before are unchanged): what a killed
    # sample loses. The paper preset's N = 8000 steps take minutes, so it checkpoints every 5
    if p.get("checkpoint_every"):
        budget["checkpoint_every"] = int(p["checkpoint_every"])
    # quench_checkpoint_every: quench minimisations between checkpoints (the same way: only where
    # named). The paper preset's quench is most of a day at N = 8000 (~20 s per minimisation)
    if p.get("quench_checkpoint_every"):
        budget["quench_checkpoint_every"] = int(p["quench_checkpoint_every"])
    # shared_jamming: true = one quench jamming search per (phi_g, seed), made in prep/ and continued
    # to each P0 (bit for bit the quench each sample would make; 36-52 % of a P0 = 10 quench at
    # N = 1000, docs/aqs_fidelity.md). Part of a sample's identity: only presets that name it carry it
    sj = p.get("shared_jamming", False)
    if not isinstance(sj, bool):
        raise SystemExit(f"error: shared_jamming must be true or false, got {sj!r}")
    if sj:
        budget["shared_jamming"] = True
    tasks = []
    # order: seed outermost (a run stopped early has the same number of samples in every group),
    # and within one seed the cheapest samples first by the cost model (P0 = 10 before P0 = 1e-2)
    for s in range(p["samples"]):
        seed_tasks = []
        for p0 in p["p0"]:
            for pg in p["phi_g"]:
                seed_tasks.append(dict(key=sample_key(p0, pg, s), n=p["n"], d=p["d"], phi_g=pg,
                                       sweeps=sweeps[pg], swap_window=p.get("swap_window"), p0=p0,
                                       max_strain=p["max_strain"], step=steps[p0], seed=s, tol=p["tol"],
                                       dphi0=p["dphi0"], dphi_min=p["dphi_min"], dphi_p=p["dphi_p"], **adaptive,
                                       **chain, **budget, **({"aqs_minimizer": mins[p0]} if mins[p0] else {})))
        tasks += sorted(seed_tasks, key=shared_sample_seconds)
    if not p.get("groups"):
        return tasks
    # groups: more samples beside the grid, each task built as a grid task is (the grid's tasks
    # stay what they are: a run of the grid alone is continued by adding groups)
    common = dict(n=p["n"], d=p["d"], tol=p["tol"], dphi0=p["dphi0"], dphi_min=p["dphi_min"], dphi_p=p["dphi_p"],
                  **adaptive, **{k: v for k, v in budget.items() if k != "shared_jamming"})
    made = {t["key"]: "the grid (phi_g x p0 x samples)" for t in tasks}
    for i, g in enumerate(group_specs(p, sweeps, steps, mins)):
        for s in range(*g["seeds"]):
            for p0 in g["p0"]:
                for pg in g["phi_g"]:
                    t = dict(key=sample_key(p0, pg, s), **common, phi_g=pg, p0=p0, max_strain=g["max_strain"],
                             step=g["step"][p0], seed=s)
                    if pg is not None:  # (a random start has no swap MC: its keys keep their defaults)
                        # (chain_spacing: the first seed's chain is the group's independent one, from
                        # the ladder if any; every later seed's continues the one before it)
                        link = g["chain_spacing"] is not None and s > g["seeds"][0]
                        t.update(sweeps=g["sweeps"][pg], swap_window=p.get("swap_window"), **chain,
                                 **({"max_sweeps": g["max_sweeps"][pg]} if g["max_sweeps"].get(pg) else {}),
                                 **({"ladder_from": g["ladder_from"][pg]} if g["ladder_from"].get(pg) and not link
                                    else {}),
                                 **({"eq_rule": g["eq_rule"]} if g["eq_rule"] else {}),
                                 **({"chain_spacing": g["chain_spacing"]} if link else {}))
                    elif g.get("phi_start") is not None:
                        t["phi_start"] = g["phi_start"]
                    if g["snapshot_strains"]:
                        t["snapshot_strains"] = list(g["snapshot_strains"])
                    if g["shared_jamming"]:
                        t["shared_jamming"] = True
                    if g["aqs_minimizer"][p0]:
                        t["aqs_minimizer"] = g["aqs_minimizer"][p0]
                    if t["key"] in made:
                        raise SystemExit(f"error: parameter groups[{i}] makes sample {t['key']}, which "
                                         f"{made[t['key']]} makes already: give the groups other seeds, phi_g or p0")
                    made[t["key"]] = f"groups[{i}]"
                    tasks.append(t)
    _check_shared_preps(tasks)
    # (seed outermost over the grid and the groups alike, the cheapest first within a seed)
    return sorted(tasks, key=lambda t: (t["seed"], shared_sample_seconds(t)))


def sample_key(p0, phi_g, seed) -> str:
    """The name of a sample's store (samples/<key>.h5): ``P<p0>_phig<phi_g>_s<seed>``, a random
    start (phi_g None) ``P<p0>_random_s<seed>``."""
    return f"P{p0:g}_random_s{seed}" if phi_g is None else f"P{p0:g}_phig{phi_g:g}_s{seed}"


def prep_identity(t: dict) -> dict:
    """What sample task ``t`` asks of its preparation: `granshear.pipeline.PREP_KEYS` and, with
    shared_jamming, the keys of its jamming search (SEARCH_KEYS), unset keys at their defaults."""
    from granshear.pipeline import PREP_KEYS, SAMPLE_DEFAULTS, SEARCH_KEYS

    keys = PREP_KEYS + (SEARCH_KEYS if t.get("shared_jamming") else ())
    return {k: t.get(k, SAMPLE_DEFAULTS.get(k)) for k in keys}


def _check_shared_preps(tasks):
    """Samples that share a preparation (`prep_key`: one (phi_g, seed)) must ask for the same one
    (`prep_identity`): SystemExit naming two samples and the keys by which they differ."""
    seen = {}
    for t in tasks:
        want = prep_identity(t)
        other = seen.setdefault(prep_key(t), (t["key"], want))
        diff = sorted(k for k in set(want) | set(other[1]) if want.get(k) != other[1].get(k))
        if diff:
            raise SystemExit(f"error: samples {other[0]} and {t['key']} start from one preparation "
                             f"({prep_key(t)}) but ask for different ones (differ: {diff}): give the group "
                             "the same sweeps, max_sweeps and shared_jamming for that phi_g, or other seeds")


#: the keys of one entry of a preset's ``groups`` (samples beside the grid phi_g x p0 x samples)
#: and what each takes; phi_g, p0 and seeds are required, the others default to the grid's
GROUP_KEYS = {
    "phi_g": 'a non-empty list of phi_g (swap MC at each), or "none" (random starts: no swap MC)',
    "p0": "a non-empty list of target pressures P0 > 0",
    "seeds": "[first, stop]: the samples' seeds first, ..., stop - 1 (integers, 0 <= first < stop)",
    "sweeps": "the first swap-MC chunk's sweeps: one integer >= 1 or one per phi_g (default: the grid's, "
              "for a phi_g of the grid)",
    "max_sweeps": "the swap-MC chain's bound on all its sweeps: one integer or one per phi_g, each >= 1.2 sweeps "
                  "+ 100 (default: 8 sweeps)",
    "max_strain": "the largest strain, a number > 0 (default: the grid's max_strain)",
    "step": "the AQS step: one number > 0 or one per p0 of the group (default: the grid's step of that P0)",
    "snapshot_strains": "a list of strains in [0, max_strain] on the step path, at which each sample keeps its "
                        "packing (default: none)",
    "shared_jamming": "true or false: one jamming search per (phi_g, seed) shared by the P0 values (default: "
                      "the grid's shared_jamming)",
    "phi_start": 'the random packing fraction of a random start, in (0, 1) (phi_g = "none" only; default 0.62)',
    "ladder_from": "the compression ladder: one packing fraction or one per phi_g, each below its phi_g: the "
                   "chain starts from the equilibrated preparation of the same seed at that phi_g, compressed "
                   "(needs min_tau; default: grown at phi_g)",
    "eq_rule": "the swap-MC chains' equilibration rule: 'settled-v2' or 'settled-eos-v1' (settled-v2 and Z agreeing "
               "with the bracketed equilibrium Z tabulated in granshear.swapmc.eos for each phi_g; its preparations are "
               "named prep_phig<phi_g>_s<seed>_eos; needs min_tau; default: the pipeline's settled-v2)",
    "chain_spacing": "a number > 0: the group's preparations at each phi_g as the states of one swap-MC chain, this "
                     "many tau_alpha apart (its first seed's an independent chain judged by its rule, from the ladder "
                     "if ladder_from; each next seed's that chain continued, prep_..._chain, accepted where F_s fell "
                     "below 1/e; needs min_tau; default: independent preparations)",
}


def group_specs(p: dict, sweeps: dict, steps: dict, mins: dict) -> list:
    """The entries of ``p['groups']`` checked and completed from the grid's values (``sweeps``
    per phi_g, ``steps`` and ``mins`` per P0 of the grid): dicts with every key of `GROUP_KEYS`,
    phi_g a list (None: a random start), seeds (first, stop), sweeps/max_sweeps per phi_g, step
    and aqs_minimizer per P0. Bad input: SystemExit naming ``groups[i].<key>`` and what it takes."""
    import math

    from granshear.shear.path import strain_path
    from granshear.swapmc.grow import PHI_MAX
    from granshear.validate import MAX_STEPS

    groups = p["groups"]
    if not isinstance(groups, (list, tuple)):
        raise SystemExit(f"error: parameter groups must be a list of tables (keys {sorted(GROUP_KEYS)}), "
                         f"got {groups!r}")

    def fail(i, key, v, why=None):
        raise SystemExit(f"error: parameter groups[{i}].{key} must be {why or GROUP_KEYS[key]}, got {v!r}")

    def number(v, lo=0.0, hi=math.inf, lo_open=True, integer=False):
        ok = (isinstance(v, int) if integer else isinstance(v, (int, float))) and not isinstance(v, bool)
        return ok and math.isfinite(v) and (v > lo if lo_open else v >= lo) and v < hi

    def numbers(i, key, v, **kw):
        if not (isinstance(v, (list, tuple)) and v and all(number(x, **kw) for x in v)):
            fail(i, key, v)
        return list(v)

    def per(i, key, v, over, integer):
        """One value for every item of ``over``, or a list with one each: {item: value}."""
        vals = v if isinstance(v, (list, tuple)) else [v] * len(over)
        if len(vals) != len(over) or not all(number(x, integer=integer) for x in vals):
            fail(i, key, v, f"{GROUP_KEYS[key]} (one value, or one per item of {list(over)})")
        return dict(zip(over, vals))

    out = []
    for i, g in enumerate(groups):
        if not isinstance(g, dict):
            raise SystemExit(f"error: parameter groups[{i}] must be a table with keys {sorted(GROUP_KEYS)}, got {g!r}")
        bad = sorted(set(g) - set(GROUP_KEYS))
        if bad:
            raise SystemExit(f"error: unknown key(s) {bad} in parameter groups[{i}]; known: {sorted(GROUP_KEYS)}")
        for key in ("phi_g", "p0", "seeds"):
            if key not in g:
                raise SystemExit(f"error: parameter groups[{i}] needs {key}: {GROUP_KEYS[key]}")
        random = isinstance(g["phi_g"], str)
        if random and g["phi_g"].lower() != "none":
            fail(i, "phi_g", g["phi_g"])
        top = float(np.nextafter(PHI_MAX.get(p["d"], 1.0), 2.0))  # (phi_g <= PHI_MAX, as the grid's)
        pgs = [None] if random else numbers(i, "phi_g", g["phi_g"], hi=top, lo_open=False)
        p0s = numbers(i, "p0", g["p0"])
        seeds = g["seeds"]
        if not (isinstance(seeds, (list, tuple)) and len(seeds) == 2 and all(number(x, lo_open=False, integer=True)
                                                                            for x in seeds) and seeds[0] < seeds[1]):
            fail(i, "seeds", seeds)
        if random and any(k in g for k in ("sweeps", "max_sweeps")):
            fail(i, "sweeps" if "sweeps" in g else "max_sweeps", g.get("sweeps", g.get("max_sweeps")),
                 'left out for random starts (phi_g = "none": no swap MC)')
        if not random and "phi_start" in g:
            fail(i, "phi_start", g["phi_start"], 'left out where phi_g is given (phi_start: random starts only)')
        if "phi_start" in g and not number(g["phi_start"], hi=1.0):
            fail(i, "phi_start", g["phi_start"])
        sw, mx = {}, {}
        if not random:
            if "sweeps" in g:
                sw = per(i, "sweeps", g["sweeps"], pgs, True)
                if not all(x >= 1 for x in sw.values()):
                    fail(i, "sweeps", g["sweeps"])
            else:
                missing = [x for x in pgs if x not in sweeps]
                if missing:
                    fail(i, "sweeps", None, f"given for phi_g = {missing[0]:g} (not a phi_g of the grid, whose "
                                            "sweeps it would take)")
                sw = {x: sweeps[x] for x in pgs}
            if "max_sweeps" in g:
                mx = per(i, "max_sweeps", g["max_sweeps"], pgs, True)
                low = [x for x in pgs if mx[x] < sw[x] + max(100, sw[x] // 5)]
                if low:
                    fail(i, "max_sweeps", g["max_sweeps"], f"at least the first chunk and its tuning (sweeps + "
                                                          f"max(100, sweeps // 5) = "
                                                          f"{sw[low[0]] + max(100, sw[low[0]] // 5)} at phi_g = "
                                                          f"{low[0]:g})")
        lf = {}
        if "ladder_from" in g:
            if random:
                fail(i, "ladder_from", g["ladder_from"], 'left out for random starts (phi_g = "none": no swap MC)')
            lf = per(i, "ladder_from", g["ladder_from"], pgs, False)
            if not all(0 < lf[x] < x for x in pgs) or not p.get("min_tau"):
                fail(i, "ladder_from", g["ladder_from"])
        er = g.get("eq_rule")
        if er is not None:
            from granshear.pipeline import EQ_RULES
            from granshear.swapmc.eos import bracketed_z

            if random or er not in EQ_RULES or not p.get("min_tau"):
                fail(i, "eq_rule", er)
            if er == "settled-eos-v1":
                for x in pgs:
                    try:
                        bracketed_z(p["n"], p["d"], x, p.get("swap_window"))
                    except ValueError as e:
                        fail(i, "eq_rule", er, f"a rule whose bracketed Z is tabulated at every phi_g of the group ({e})")
        cs = g.get("chain_spacing")
        if cs is not None and (random or not number(cs) or not p.get("min_tau")):
            fail(i, "chain_spacing", cs)
        ms = g.get("max_strain", p["max_strain"])
        if not number(ms):
            fail(i, "max_strain", ms)
        if "step" in g:
            st = per(i, "step", g["step"], p0s, False)
            if not all(x > 0 for x in st.values()):
                fail(i, "step", g["step"])
        else:
            missing = [x for x in p0s if x not in steps]
            if missing:
                fail(i, "step", None, f"given for p0 = {missing[0]:g} (not a p0 of the grid, whose step it would take)")
            st = {x: steps[x] for x in p0s}
        for x in st.values():
            if x > ms or ms / x > MAX_STEPS:
                fail(i, "step", g.get("step", x), f"at most max_strain ({ms:g}) and at least max_strain / "
                                                  f"{MAX_STEPS:.0e}")
        snaps = g.get("snapshot_strains", [])
        if not isinstance(snaps, (list, tuple)) or not all(number(x, lo_open=False) and x <= ms for x in snaps):
            fail(i, "snapshot_strains", snaps)
        if snaps and p.get("max_step"):
            fail(i, "snapshot_strains", snaps, "empty with adaptive steps (max_step > 0): they have no fixed path")
        for x in st.values():
            path = strain_path([0.0, ms], x)
            # (exactly on it: the shear would label the nearest step, up to half a step away)
            off = [e for e in snaps if np.min(np.abs(path - e)) > 1e-6 * x]
            if off:
                fail(i, "snapshot_strains", snaps, f"on the strain path of step {x:g} (multiples of the step; "
                                                   f"{off[0]:g} is not)")
        sj = g.get("shared_jamming", bool(p.get("shared_jamming", False)))
        if not isinstance(sj, bool):
            fail(i, "shared_jamming", sj)
        if isinstance(p.get("aqs_minimizer"), (list, tuple)) and any(x not in mins for x in p0s):
            fail(i, "p0", g["p0"], "a p0 of the grid where aqs_minimizer is one per p0 (the group takes the grid's)")
        out.append(dict(phi_g=pgs, p0=p0s, seeds=(int(seeds[0]), int(seeds[1])), sweeps=sw, max_sweeps=mx,
                        max_strain=float(ms), step=st, snapshot_strains=[float(x) for x in snaps],
                        shared_jamming=sj, phi_start=g.get("phi_start"), ladder_from=lf, eq_rule=er,
                        chain_spacing=None if cs is None else float(cs),
                        aqs_minimizer={x: None if mins.get(x, p.get("aqs_minimizer")) == "fire"
                                       else mins.get(x, p.get("aqs_minimizer")) for x in p0s}))
    return out


def analyse_group(curves, p):
    """The per-group analysis `granshear.analysis.GroupAnalysis` (average curve, nu, yield point
    of the average curve, single-sample breaking points; errors by bootstrap over samples) as a
    dict; no raw-maximum fallback: eps_Y is NaN (with ``yield_message``) where the polynomial peak
    fit of the average curve fails."""
    from granshear.analysis import analyse_group as analyse

    r = analyse(curves, eps_min=p["eps_min"], x=p["x"], c=p["c"]).as_dict()
    # eps_peak: the same yield point where the fit works, else the largest point of the average
    # curve (a cruder estimate of the peak, biased by the noise; bootstrap errors too), so that
    # groups whose peak window is too coarsely sampled for the fit still get a number
    rp = analyse(curves, eps_min=p["eps_min"], x=p["x"], c=p["c"], yield_fallback="raw_max").as_dict()
    r.update(eps_peak=rp["eps_Y"], eps_peak_err=rp["eps_Y_err"], peak_method=rp["yield_method"])
    return r




#: the columns table.csv (and docs/data/fig3_deep_table.csv) holds at least, in this order first
TABLE_COLUMNS = ("p0", "phi_g", "samples", "eps_Y", "eps_Y_err", "eps_Y_sys", "nu", "nu_err", "eps_b", "eps_b_err",
                 "sigma_Y", "sigma_Y_err")


def analyse_groups(groups: dict, summaries: list, p: dict) -> tuple:
    """(results, rows): the per-group analysis of ``groups`` ({(p0, phi_g): [(strain, stress,
    pressure)]}, phi_g None for random starts; groups of any sizes, curves of any lengths: each
    group's average curve ends where its shortest curve does, ``strain_max``) with the sample
    summaries (phi_j, n_tau), ``results`` by group, ``rows`` the table rows by `group_order`."""
    results = {key: dict(analyse_group([c[:2] for c in cs], p), **pressure_columns(cs),
                         **nu_window_scan([c[:2] for c in cs], p), **yield_estimates([c[:2] for c in cs], p))
               for key, cs in groups.items()}
    rows = []
    for (p0, pg), r in sorted(results.items(), key=lambda kv: group_order(kv[0])):
        mine = [s for s in summaries if s["p0"] == p0 and s["phi_g"] == pg]
        phij = np.array([s["phi_j"] for s in mine])
        ntau = np.array([np.nan if s.get("n_tau") is None else s["n_tau"] for s in mine], float)
        rows.append(dict(P0=p0, phi_g=pg, samples=r["n_samples"], phi_j=float(np.mean(phij)),
                         phi_j_err=float(np.std(phij, ddof=1) / np.sqrt(len(phij))) if len(phij) > 1 else float("nan"),
                         n_tau_min=float(np.nanmin(ntau)) if np.isfinite(ntau).any() else float("nan"), nu=r["nu"],
                         nu_err=r["nu_err"], eps_Y=r["eps_Y"], eps_Y_err=r["eps_Y_err"], sigma_Y=r["sigma_Y"],
                         sigma_Y_err=r["sigma_Y_err"], eps_b=r["eps_b"], eps_b_err=r["eps_b_err"],
                         overshoot=r["overshoot"], overshoot_err=r["overshoot_err"],
                         yield_method=r["yield_method"], error_method=r["error_method"], eps_peak=r["eps_peak"],
                         eps_peak_err=r["eps_peak_err"], peak_method=r["peak_method"],
                         **{k: r[k] for k in PRESSURE_COLUMNS},
                         **{k: r[k] for k in r if k.startswith("nu_from")},
                         **{k: r[k] for k in YIELD_SYS_COLUMNS},
                         strain_max=float(np.asarray(r["strain"])[-1])))
    return results, rows


def write_table(rows: list, path: Path) -> Path:
    """``rows`` as CSV: the `TABLE_COLUMNS` first (``p0`` beside the rows' ``P0``; a random start's
    phi_g as "none"), then every other column in the rows' order."""
    flat = [dict(r, p0=r["P0"], phi_g=phi_g_text(r["phi_g"]) if r["phi_g"] is None else r["phi_g"]) for r in rows]
    first = [c for c in TABLE_COLUMNS if c in flat[0]]
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=first + [c for c in flat[0] if c not in first])
        w.writeheader()
        w.writerows(flat)
    return path


def longer_samples(groups: dict, p: dict) -> list:
    """Groups whose curves end at different strains (e.g. deep's phi_g = 0.60 near jamming: the
    central run's samples to 0.25, the new ones to 0.40): their table row ends at the shortest
    curve; here the samples that reach the group's largest strain are analysed alone, to it. Rows
    P0, phi_g, samples (of the group's), strain_max and the analysis' values with errors."""
    out = []
    for key in sorted(groups, key=group_order):
        ends = np.array([float(np.asarray(c[0])[-1]) for c in groups[key]])
        if ends.max() - ends.min() <= 1e-9:
            continue
        far = [c for c, e in zip(groups[key], ends) if e >= ends.max() - 1e-9]
        r = analyse_group([c[:2] for c in far], p)
        out.append(dict(P0=key[0], phi_g=key[1], samples=len(far), of_samples=len(groups[key]),
                        strain_max=float(ends.max()), nu=r["nu"], nu_err=r["nu_err"], eps_Y=r["eps_Y"],
                        eps_Y_err=r["eps_Y_err"], eps_peak=r["eps_peak"], eps_peak_err=r["eps_peak_err"],
                        peak_method=r["peak_method"], sigma_Y=r["sigma_Y"], sigma_Y_err=r["sigma_Y_err"],
                        eps_b=r["eps_b"], eps_b_err=r["eps_b_err"], overshoot=r["overshoot"],
                        overshoot_err=r["overshoot_err"], error_method=r["error_method"]))
    return out


def group_notes(results) -> list:
    """Per group and quantity whose value is NaN, the reason the analysis gave (`GroupAnalysis`'
    messages): rows P0, phi_g, quantity, reason."""
    out = []
    for (p0, pg), r in sorted(results.items(), key=lambda kv: group_order(kv[0])):
        for k in sorted(x for x in r if x.endswith("_message") and r[x]):
            out.append(dict(P0=p0, phi_g=pg, quantity=k[: -len("_message")], reason=str(r[k])))
    return out


#: starts of the nu fit window scanned beside the paper's eps_min (analysis only, not a run
#: parameter, so stored runs are unchanged). Near jamming at N <= 1000 many packings unjam in the
#: first steps and re-jam at eps ~ 0.004-0.03 (README, central run): a window opening before that
#: fits the re-jamming rise of those curves as well as the hardening.
NU_WINDOW_STARTS = (0.02, 0.03, 0.05)


def nu_window_scan(curves, p) -> dict:
    """nu of the average curve (bootstrap errors) with the fit window opening at each of
    `NU_WINDOW_STARTS` instead of ``p['eps_min']`` (closing as the paper's, sigma < x sigma_max):
    keys ``nu_from<eps>``, ``nu_from<eps>_err``; NaN where the window is too short."""
    from granshear.analysis import analyse_group as analyse

    out = {}
    for em in NU_WINDOW_STARTS:
        r = analyse(curves, eps_min=em, x=p["x"], c=p["c"]).as_dict()
        out[f"nu_from{em:g}"], out[f"nu_from{em:g}_err"] = r["nu"], r["nu_err"]
    return out


#: the table columns of `yield_estimates` (after the columns of the first tables, which keep their values)
YIELD_SYS_COLUMNS = ("eps_Y_spline", "eps_Y_spline_err", "eps_Y_spline_bandwidth", "eps_Y_sys", "eps_Y_choice_min",
                     "eps_Y_choice_max", "eps_Y_choices_ok")


def yield_estimates(curves, p) -> dict:
    """The yield strain of the average curve by the independent estimator and its systematic
    error (`granshear.analysis.yield_estimators`): ``eps_Y_spline`` (± ``eps_Y_spline_err``,
    bootstrap over samples; bandwidth by leave-one-sample-out cross-validation) and ``eps_Y_sys``,
    half the range of eps_Y over `DEFAULT_CHOICES` (polynomial height and strain windows, degrees
    6-10, the spline), with the smallest and largest value and their choices (``*_by``), the
    choices that succeed, the spline's bootstrap resamples with a peak (``eps_Y_spline_resamples_ok``)
    and ``spline_message`` where the spline has no peak or no error."""
    from granshear.analysis.yield_estimators import DEFAULT_CHOICES, SplinePeak, YieldSystematics

    nan = float("nan")
    out = dict(eps_Y_spline=nan, eps_Y_spline_err=nan, eps_Y_spline_bandwidth=nan)
    sp = None
    try:
        sp = SplinePeak(c=p["c"]).compute(curves)
        out.update(eps_Y_spline=sp.eps_Y, eps_Y_spline_err=sp.eps_Y_err, eps_Y_spline_bandwidth=sp.bandwidth_used,
                   eps_Y_spline_resamples_ok=f"{sp.n_resample_ok} of {sp.n_resample}")
        if sp.messages:
            out["spline_message"] = "; ".join(sp.messages.values())
    except ValueError as exc:
        out["spline_message"] = str(exc)
    ys = YieldSystematics(c=p["c"]).compute(curves, spline=sp)
    (lo, lo_by), (hi, hi_by) = ys.eps_Y_range
    out.update(eps_Y_sys=ys.eps_Y_sys, eps_Y_choice_min=lo, eps_Y_choice_max=hi, eps_Y_choices_ok=ys.n_ok,
               eps_Y_choice_min_by=lo_by, eps_Y_choice_max_by=hi_by, eps_Y_choices=len(DEFAULT_CHOICES))
    return out


def yield_sys_table(rows, results) -> list:
    """Report rows of the section on eps_Y's estimators: per group the paper's estimator and the
    spline with their bootstrap errors, the range over the analysis choices (and which give its
    ends), the systematic error and how many choices succeed."""
    out = []
    for r in rows:
        x = results[(r["P0"], r["phi_g"])]
        rng = "–" if not np.isfinite(r["eps_Y_choice_min"]) else (
            f"{r['eps_Y_choice_min']:.4f} ({x['eps_Y_choice_min_by']}) – {r['eps_Y_choice_max']:.4f} "
            f"({x['eps_Y_choice_max_by']})")
        out.append({"P0": f"{r['P0']:g}", "φg": phi_g_text(r["phi_g"]), "samples": str(r["samples"]),
                    "ε_Y paper (poly 8, σ ≥ 0.9 max)": pm(r["eps_Y"], r["eps_Y_err"]),
                    "ε_Y spline": pm(r["eps_Y_spline"], r["eps_Y_spline_err"]),
                    "spline b": f"{r['eps_Y_spline_bandwidth']:.3g}" if np.isfinite(r["eps_Y_spline_bandwidth"]) else "–",
                    "spline resamples with a peak": x.get("eps_Y_spline_resamples_ok", "–"),
                    "range over the choices": rng,
                    "ε_Y sys (half range)": f"{r['eps_Y_sys']:.4f}" if np.isfinite(r["eps_Y_sys"]) else "–",
                    "choices with a value": f"{r['eps_Y_choices_ok']} of {x['eps_Y_choices']}"})
    return out


def pm(value, err=None) -> str:
    """``value ± err`` to the error's second significant digit ("–" for NaN; the value alone to
    3 digits where the error is missing)."""
    if value is None or not np.isfinite(value):
        return "–"
    if err is None or not np.isfinite(err) or err <= 0:
        return f"{value:.3g}"
    digits = max(0, 1 - int(math.floor(math.log10(err))))
    return f"{value:.{digits}f} ± {err:.{digits}f}"


def summary_table(rows) -> list:
    """The table rows as the README shows them: values with their errors (bootstrap over samples
    from 3 samples on, else the fits' own, marked "fit"), eps_Y where the paper's peak fit works
    and the peak of the average curve otherwise (marked "raw max")."""
    out = []
    for r in rows:
        peak = pm(r["eps_peak"], r["eps_peak_err"]) + (" (raw max)" if r["peak_method"] == "raw max" else "")
        out.append({"P0": f"{r['P0']:g}", "φg": phi_g_text(r["phi_g"]), "samples": str(r["samples"]),
                    "errors": "bootstrap" if r["error_method"] == "bootstrap" else "fit",
                    "τα covered (min)": f"{r['n_tau_min']:.1f}", "φj": pm(r["phi_j"], r["phi_j_err"]),
                    "ν": pm(r["nu"], r["nu_err"]),
                    "ν (ε ≥ 0.03)": pm(r.get("nu_from0.03", math.nan), r.get("nu_from0.03_err", math.nan)),
                    "ε_Y (peak fit) or peak": peak,
                    "σ_Y": pm(r["sigma_Y"], r["sigma_Y_err"]), "ε_b": pm(r["eps_b"], r["eps_b_err"]),
                    "overshoot": pm(r["overshoot"], r["overshoot_err"]),
                    "P at ε_max": pm(r["P_end"], r["P_end_err"]),
                    "unjam / re-jam ε (samples)": "–" if not r["n_unjammed"] else
                    f"{pm(r['unjam_eps'])} / {pm(r['rejam_eps'])} ({r['n_unjammed']})"})
    return out


def cost_table(costs_by_group: dict, workers: int) -> tuple:
    """The measured cost of the samples analysed: one row per (P0, phi_g) (swap MC per preparation,
    quench and AQS per sample: mean and range in minutes, AQS seconds per step and FIRE iterations
    per step, the group's core-hours with each preparation counted once) and the text with the
    totals (`granshear.runstatus.cost_summary`). ``costs_by_group``: {(p0, phi_g): [sample_cost]}."""
    from granshear.runstatus import cost_summary

    def mrange(v, scale=60.0, fmt=".3g"):
        v = np.array([x for x in v if x is not None], float) / scale
        return "–" if not v.size else f"{v.mean():{fmt}} ({v.min():{fmt}}–{v.max():{fmt}})"

    rows = []
    for (p0, pg), cs in sorted(costs_by_group.items(), key=lambda kv: group_order(kv[0])):
        preps = {c.get("prep", c["store"]): c.get("swapmc_seconds") for c in cs}
        steps = sum(c.get("aqs_steps", 0) for c in cs)
        aqs = sum(c.get("aqs_seconds", 0.0) for c in cs)
        rows.append({"P0": f"{p0:g}", "φg": phi_g_text(pg), "samples": str(len(cs)),
                     "swap MC min per preparation": mrange(preps.values()),
                     "quench min": mrange([c.get("quench_seconds") for c in cs]),
                     "minimisations per quench": mrange([c.get("quench_minimizations") for c in cs], 1.0, ".0f"),
                     "AQS min": mrange([c.get("aqs_seconds") for c in cs]),
                     "AQS s per step": f"{aqs / steps:.3g}" if steps else "–",
                     "FIRE iterations per step": f"{sum(c.get('aqs_iterations', 0) for c in cs) / steps:.3g}"
                     if steps else "–",
                     "core-h": f"{cost_summary(cs)['core_hours']:.2f}"})
    tot = cost_summary([c for cs in costs_by_group.values() for c in cs], workers)
    text = (f"Measured, read from the stores (wall seconds of the worker that made each stage; AQS: the sum of "
            f"the stored steps, so work lost to an interruption and recomputed is not counted). The "
            f"{tot['samples']} samples and their {tot['preparations']} preparations took "
            f"**{tot['core_hours']:.1f} core-hours** (swap MC {tot['swapmc_hours']:.1f}, quench "
            f"{tot['quench_hours']:.1f}, AQS {tot['aqs_hours']:.1f}): {tot['wall_hours']:.1f} h on {workers} busy "
            "worker(s). A preparation is shared by the samples of one (phi_g, seed) at both P0: counted once in "
            "the total, in full in each group's core-h.")
    return rows, text


PRESSURE_COLUMNS = ("P_end", "P_end_err", "n_unjammed", "unjam_eps", "rejam_eps")


def pressure_columns(curves) -> dict:
    """The pressure side of one group of (strain, stress, pressure) curves at constant volume:
    P at the largest strain (mean, SEM over samples; shear raises it far above P0 near jamming,
    the paper's dilatancy), the number of samples that unjam (P < `P_UNJAM`) on the way and the
    medians of their unjamming and re-jamming strains (`jamming_transitions`; NaN where none)."""
    from granshear.analysis import jamming_transitions

    p_end = np.array([float(np.asarray(c[2], float)[-1]) for c in curves])
    tr = np.array([jamming_transitions(c[0], c[2]) for c in curves], float).reshape(-1, 2)

    def median(v):
        v = v[np.isfinite(v)]
        return float(np.median(v)) if v.size else float("nan")

    return dict(P_end=float(np.mean(p_end)),
                P_end_err=float(np.std(p_end, ddof=1) / np.sqrt(p_end.size)) if p_end.size > 1 else float("nan"),
                n_unjammed=int(np.isfinite(tr[:, 0]).sum()), unjam_eps=median(tr[:, 0]), rejam_eps=median(tr[:, 1]))


def main(argv=None):
    from granshear.ensemble import run_ensemble
    from granshear.pipeline import sample_task
    from granshear.store import Store
    from granshear.workflow import format_cost, prepare_out, resolve_params, scene_parser, write_report

    ap = scene_parser(__doc__, PRESETS, "runs/fig3_yielding")
    ap.add_argument("--analyse-finished", action="store_true",
                    help="run nothing: analyse the samples of --out finished so far (a run longer than a "
                         "session; groups with fewer samples than asked are marked in the table)")
    ap.add_argument("--prepare-only", action="store_true",
                    help="run only the swap-MC preparations the unfinished samples need (into --out/prep/) and "
                         "exit: e.g. those of a larger `samples` on a core that a running run leaves idle; the "
                         "run then reuses them")
    ap.add_argument("--only", nargs="+", default=None, metavar="KEY",
                    help="with --prepare-only: only the preparations whose key matches one of these patterns "
                         "(shell-style, e.g. 'prep_phig0.65_s[01]'), and the ladder rungs they start from; e.g. "
                         "the first seeds of the deepest groups, started before the rest. Without it: only the "
                         "samples whose key matches (e.g. 'P10_random_s*' 'P0.01_phig0.6_s1[0-5]'), with the "
                         "preparations they need; then all finished samples of --out are analysed")
    p, args = resolve_params(ap, PRESETS, argv)
    if args.only and args.analyse_finished:
        raise SystemExit("error: --only selects what to run: --analyse-finished runs nothing")
    if args.prepare_only and args.analyse_finished:
        raise SystemExit("error: --prepare-only and --analyse-finished exclude each other")
    tasks = tasks_for(p)
    import os

    workers = 1 if args.serial else (args.workers or os.cpu_count() or 1)
    print(f"fig3_yielding, preset '{p['preset']}': {len(tasks)} samples, N = {p['n']}")
    if p.get("groups"):  # (a run continuing another: the work left to do, per group)
        ge = group_estimate(p, args.out)
        print(format_group_estimate(ge, workers))
        est = ge["low_hours"] * 3600
        print(format_cost(est, ge["todo"], workers) + " (the lower end)")
    else:
        est = estimate_core_seconds(p)
        print(format_cost(est, len(tasks), workers))
    if est / max(workers, 1) > 2 * 3600:  # (issue 17's budget: 2 hours on one 2-core machine)
        print(f"that is {est / max(workers, 1) / 7200:.0f}x a 2-hour run on {workers} worker(s); the `local` preset "
              "is sized to fit 2 hours on 2 cores")
    if args.estimate_only:
        return 0
    if args.analyse_finished and not (Path(args.out) / "params.json").is_file():
        raise SystemExit(f"error: --analyse-finished: {args.out} is not a run folder of this scene (no params.json)")
    out = prepare_out(args.out, p, unused=group_unused(args.out, p))
    t0 = time.perf_counter()

    def run(fn, ts, where, run_name):
        return run_ensemble(fn, ts, where, serial=args.serial, n_workers=args.workers, scheduler=args.scheduler,
                            run_name=run_name)

    if args.only and not args.prepare_only:  # (a subset of the samples now; the analysis reads all finished)
        import fnmatch

        chosen = [t for t in tasks if any(fnmatch.fnmatchcase(t["key"], pat) for pat in args.only)]
        if not chosen:
            raise SystemExit(f"error: --only {' '.join(args.only)} matches no sample of this run (keys like "
                             f"{', '.join(t['key'] for t in tasks[:2])}, {tasks[-1]['key']})")
        print(f"--only: {len(chosen)} of the {len(tasks)} samples")
        run(sample_task, with_shared_preps(chosen, out, run), out / "samples", "sample")
        print(f"those samples done in {time.perf_counter() - t0:.0f} s; analysing all finished samples of {out}")
    if args.analyse_finished or (args.only and not args.prepare_only):
        from granshear.ensemble import sample_is_complete

        planned = len(tasks)
        tasks = [t for t in tasks if sample_is_complete(out / "samples" / f"{t['key']}.h5", "sample")]
        if not tasks:
            raise SystemExit(f"error: --analyse-finished: no finished sample in {out / 'samples'}")
        summaries = [Store(out / "samples" / f"{t['key']}.h5", create=False).run_attrs("sample")["result"]
                     for t in tasks]
        print(f"analysing the {len(tasks)} finished samples (of {planned})")
    elif args.prepare_only:
        if args.only:
            import fnmatch

            keys = {prep_key(t) for t in tasks if t.get("phi_g") is not None or t.get("shared_jamming")}
            chosen = {k for k in keys if any(fnmatch.fnmatchcase(k, pat) for pat in args.only)}
            if not chosen:
                raise SystemExit(f"error: --only {' '.join(args.only)} matches no preparation of this run (keys like "
                                 f"{sorted(keys)[:3]})")
            tasks = [t for t in tasks if prep_key(t) in chosen or _is_rung_of(t, tasks, chosen)]
        preps = {prep_key(t) for t in with_shared_preps(tasks, out, run) if t.get("prep")}
        print(f"{len(preps)} swap-MC preparation(s) ready in {out / 'prep'} after {time.perf_counter() - t0:.0f} s "
              "(the samples' run reuses them)")
        return 0
    else:
        tasks = with_shared_preps(tasks, out, run)
        summaries = run(sample_task, tasks, out / "samples", "sample")
        print(f"samples done in {time.perf_counter() - t0:.0f} s")
    from granshear.runstatus import sample_cost

    groups, costs = {}, {}
    for t in tasks:
        path = out / "samples" / f"{t['key']}.h5"
        st = Store(path, create=False)
        lg = st.read_log("shear")
        groups.setdefault((t["p0"], t["phi_g"]), []).append((lg["strain"], lg["stress"], lg["pressure"]))
        costs.setdefault((t["p0"], t["phi_g"]), []).append(sample_cost(path))
    results, rows = analyse_groups(groups, summaries, p)
    figs = plot(results, p, out)
    notes = group_notes(results)
    for n in notes:
        print(f"note: P0 = {n['P0']:g}, phi_g = {phi_g_text(n['phi_g'])}, {n['quantity']}: {n['reason']}")
    write_table(rows, out / "table.csv")
    long_rows = longer_samples(groups, p)
    if long_rows:
        write_table(long_rows, out / "table_long.csv")
    from granshear.analysis import claims_table, evaluate_claims

    # (the claims are trends over phi_g: read off the swap-MC groups; random starts have no phi_g)
    annealed = [r for r in rows if r["phi_g"] is not None]
    verdict = claim(annealed)
    verdicts = evaluate_claims(CLAIMS, annealed)
    claims = [v.as_dict() for v in verdicts]
    cost_rows, cost_text = cost_table(costs, workers)
    c_points = fig3c_points(rows, p["phi_mct"])
    (out / "summary.json").write_text(json.dumps(dict(rows=rows, verdict=verdict, claims=claims, long_rows=long_rows,
                                                      fig3c=fig3c_json(c_points)), indent=1))
    shown = [dict(r, phi_g=phi_g_text(r["phi_g"])) for r in rows]  # (random starts: phi_g "none")
    write_report(out, "Fig. 3 — yielding and non-linear elasticity", p, [
        ("Stress–strain curves", "Average over samples (shaded: standard error); fits sigma ~ eps^nu (dashed) in "
         f"eps >= {p['eps_min']} and sigma < {p['x']} sigma_max; yield points at sigma = {p['c']} sigma_max. "
         "Errors of nu, eps_Y, sigma_Y: bootstrap over samples (nu: or the fit's standard error if larger; "
         "error_method 'fit': fewer than 3 samples); eps_peak: eps_Y where the fit works, else the largest "
         "point of the average curve (peak_method 'raw max'; cruder, biased up by the noise), bootstrap errors; "
         "eps_b: mean +- SEM of the single-curve breaking points; overshoot: the average curve's largest mean "
         "over a strain window 0.01 over its mean over the last 0.02 of strain (> 1: a peak and a drop; ~1: a "
         "plateau), bootstrap errors. Pressure (constant volume): P_end = mean +- "
         "SEM of P at the largest strain; n_unjammed = samples that unjam (P < 1e-8) on the way, unjam_eps / "
         "rejam_eps the medians of their first unjamming and re-jamming strains.",
         [figs[0]]),
        ("Summary", "The table below as the README shows it (errors to two significant digits).", [],
         summary_table(rows)),
        ("The paper's claims at this size", "Each claim read off the table at 2 sigma and at 3 sigma (z: the "
         "slope over its error, or for nu > 1 / nu <= 1 the z-scores of nu - 1; 'not resolved': within 2 sigma of "
         "no trend; `granshear.analysis.evaluate_claims`). Near jamming: the smallest P0 of the run, "
         "over-compressed: the largest. Samples: those the verdict rests on; to decide at 2 sigma: the samples per "
         "group that would decide a claim not resolved, if its values stay and the errors scale as 1/sqrt(n). "
         "The eps_Y claims read each eps_Y with its bootstrap error and its systematic error eps_Y_sys in "
         "quadrature (next section).", [],
         claims_table(verdicts)),
        ("ε_Y: estimators and systematic error", YIELD_SYS_TEXT, [], yield_sys_table(rows, results)),
        ("ε_Y claims: statistical error alone and with the systematic one", "The claims on eps_Y read with "
         "the paper's estimator and with the spline's, each with its bootstrap error alone and with eps_Y_sys "
         "added in quadrature (`eps_Y_claims`).", [], eps_Y_claims(annealed)),
        ("Yielding against nu and annealing", verdict + (" (the claims and trends read the swap-MC groups: random "
                                                         "starts have no phi_g; they are in the tables and Fig. 3C)"
                                                         if len(annealed) < len(rows) else ""), figs[1:2], shown),
        ("Fig. 3C", FIG3C_TEXT + ("" if not any(d["left"] for d in c_points) else " Left out (no eps_Y: the peak "
                                  "fit failed): " + "; ".join(f"P0 = {d['p0']:g}: phi_g = "
                                                              f"{', '.join(f'{x:g}' for x in d['left'])}"
                                                              for d in c_points if d["left"]) + "."),
         figs[2:3], fig3c_table(c_points)),
        ("Fig. S7 and S8", "S7: the average curves on log-log axes with their fits, and nu against the window's "
         f"closing x (sigma < x sigma_max; the paper's x = {p['x']:g}). S8: Delta eps_Y for c = "
         f"{', '.join(f'{c:g}' for c in S8_C)} (a c whose peak fit fails on a group's curve leaves that point out).",
         plot_s7_s8(results, p, out)),
        ("nu against the start of its fit window", "nu of the average curve (bootstrap errors) with the fit "
         f"window opening at eps = {p['eps_min']:g} (the paper's) and at {', '.join(f'{e:g}' for e in NU_WINDOW_STARTS)}"
         " (closing at sigma < x sigma_max as the paper's): near jamming, curves that unjam and re-jam put their "
         "re-jamming rise into an early window. Columns nu_from<eps> of the table; their slopes are in the verdict.",
         [plot_nu_window(results, p, out)]),
        ("Cost", cost_text, [], cost_rows),
        ("Pressure under shear (constant volume)", "Average P(eps) per group (shaded: SEM); dotted: P0; dashed: "
         "the unjamming criterion P < 1e-8. Table columns P_end, n_unjammed, unjam_eps, rejam_eps.",
         [plot_pressure(groups, p, out)]),
    ] + ([("Groups whose samples reach different strains", LONGER_TEXT, [],
           [dict(r, phi_g=phi_g_text(r["phi_g"])) for r in long_rows])] if long_rows else [])
      + ([("Values not determined", "Why a group's value is NaN in the tables (the analysis of that group "
           "and quantity failed; the other groups and quantities are unaffected).", [],
           [dict(n, phi_g=phi_g_text(n["phi_g"])) for n in notes])] if notes else []))
    print(verdict)
    print(f"report: {out / 'report.md'}")
    return 0


#: Poisson ratio of the EFT curve next to Fig. 3B (the paper's Fig. 2: r = 0.97, near the
#: incompressible limit of granular packings)
EFT_POISSON = 0.97

NEAR, OVER = {"P0": "min"}, {"P0": "max"}   # near jamming: the smallest P0 of a table; over-compressed: the largest


def _claims():
    """The paper's claims that Fig. 3 and S14 test, as data (`granshear.analysis.Claim`), in the
    order of the report: (all, the over-compressed ones S14 reads too)."""
    from functools import partial

    from granshear.analysis.claims import Claim, eft_log_slope

    over = [Claim("overcompressed.no_hardening", "over-compressed they do not: nu <= 1", "nu", "<=", "Fig. S14", 1.0,
                  OVER),
            Claim("overcompressed.eps_Y_does_not_fall", "over-compressed eps_Y does not fall with phi_g", "eps_Y",
                  "does not fall", "Fig. S14", groups=OVER),
            Claim("overcompressed.sigma_Y_rises", "over-compressed sigma_Y rises with phi_g", "sigma_Y", "rises",
                  "Fig. S14", groups=OVER)]
    # the paper: "shear hardening disappears in poorly annealed (small phi_g, Fig. 3A) ... systems";
    # nu ~ 1 read as "no hardening", nu <= 1 (NOTE: an error of 0.5 or more cannot tell nu ~ 1
    # from the hardening of the deeper states: resolution 0.5)
    gone = "near jamming hardening disappears for poorly annealed states: nu ~ 1 at the smallest phi_g"
    low = {"P0": "min", "phi_g": "min"}
    eps_falls = "near jamming eps_Y falls with phi_g"
    nu_rises = "near jamming nu rises with phi_g"
    window = "fit window from eps = 0.03"
    near = [Claim("near.hardening", "near jamming the packings shear-harden: nu > 1", "nu", ">", "Fig. 3A", 1.0,
                  NEAR),
            over[0],
            Claim("near.no_hardening_poorly_annealed", gone, "nu", "<=", "Fig. 3A", 1.0, low, resolution=0.5),
            Claim("near.no_hardening_poorly_annealed_from0.03", gone, "nu_from0.03", "<=", "Fig. 3A", 1.0, low,
                  resolution=0.5, reading=window),
            Claim("near.eps_Y_falls", eps_falls, "eps_Y", "falls", "Fig. 3A, C", groups=NEAR),
            Claim("near.eps_b_falls", eps_falls, "eps_b", "falls", groups=NEAR,
                  reading="read by the single-sample breaking points"),
            Claim("near.nu_rises", nu_rises, "nu", "rises", "Fig. 3B", groups=NEAR),
            Claim("near.nu_from0.03_rises", nu_rises, "nu_from0.03", "rises", groups=NEAR, reading=window),
            Claim("near.sigma_Y_rises", "sigma_Y rises with phi_g", "sigma_Y", "rises", "Fig. 3A, B", groups=NEAR),
            *over[1:],
            Claim("near.eps_Y_falls_with_nu_as_eft", "eps_Y falls as nu grows, as the EFT says", "eps_Y", "falls",
                  "Fig. 3B", groups=NEAR, against="nu", log=True,
                  reference=("EFT", partial(eft_log_slope, poisson=EFT_POISSON)))]
    return near, over


CLAIMS, OVERCOMPRESSED_CLAIMS = _claims()


#: what the report says of Fig. 3C
FIG3C_TEXT = (
    "Delta eps_Y = eps_Y - eps_Y(0) against Delta phi_g-hat = (phi_g - phi_MCT)/phi_MCT (paper, Fig. 3C), eps_Y by "
    "the paper's estimator (the eps_Y column), eps_Y(0) the line through the two phi_g closest to phi_MCT, at "
    "phi_MCT (its error, in the legend, shifts all points of one P0 together and is not in their bars). Error "
    "bars: the bootstrap error and eps_Y_sys in quadrature. Random starts (no swap MC, phi_g none) are the least "
    "annealed state and have no Delta phi_g-hat: they stand left of the broken axis. Dotted: the power-law EFT "
    "(r = 0.97, the paper's near-jamming choice) at each group's measured nu, scaled to the eps_Y values as in "
    "Fig. 3B (the EFT's strain unit is not the packing's: its sign and relative size are the prediction) and "
    "shifted by its value at phi_MCT; near jamming only. The literature curves of the paper's panel (thermal "
    "hard spheres, state following, EPM) are not shipped (`granshear.analysis.plot_delta_eps_Y` overlays them "
    "from CSV files).")
#: what the report says of the groups whose samples reach different strains
LONGER_TEXT = (
    "A group whose samples end at different strains (a run continued with samples sheared further, e.g. deep's "
    "phi_g = 0.60 near jamming: the central run's to 0.25, the new ones to 0.40) has its table row on the strains "
    "every sample covers (column strain_max). Here the samples that reach the group's largest strain, analysed "
    "alone up to it (table_long.csv): fewer samples, the peak that may lie beyond the shorter curves.")
#: what the report says of the estimators of eps_Y and of its systematic error
YIELD_SYS_TEXT = (
    "The yield strain of the average curve (sigma = c sigma_max on the rising side, c = 0.98) by the paper's "
    "estimator (a degree-8 polynomial in the window sigma >= 0.9 max, the eps_Y column) and by an independent one, "
    "the peak of a cubic smoothing spline of the average curve (bandwidth b chosen by leave-one-sample-out "
    "cross-validation), both with bootstrap errors over samples. eps_Y_sys, the systematic error, is half the "
    "range of eps_Y over 22 analysis choices: the polynomial of degree 6, 8, 10 in the height windows sigma >= x "
    "max, x = 0.85, 0.9, 0.95, and in the strain windows from eps = 0, 0.01, 0.02, 0.04 to the end of the curve, "
    "and the spline; a choice that fails on a curve (too few points in its window, no peak) is left out. "
    "`granshear.analysis.yield_estimators`; docs/analysis.md, \"eps_Y: estimators and systematic error\".")


def eps_Y_claims(rows) -> list:
    """The claims of `CLAIMS` on eps_Y read four ways (`granshear.analysis.claims.estimator_claims`):
    with the paper's estimator (column eps_Y) and the spline's (eps_Y_spline), each with its
    bootstrap error alone and with eps_Y_sys in quadrature."""
    from granshear.analysis.claims import estimator_claims

    return estimator_claims(CLAIMS, rows, "eps_Y", {"paper (polynomial)": "eps_Y", "smoothing spline": "eps_Y_spline"})


def paper_claims(rows) -> list:
    """`CLAIMS` read off the table (`granshear.analysis.evaluate_claims`), as dicts: claim, P0,
    measure, value, z, verdict (2 sigma), verdict_3sigma, samples, samples_needed, to_decide, id."""
    from granshear.analysis import evaluate_claims

    return [v.as_dict() for v in evaluate_claims(CLAIMS, rows)]


#: the columns whose trend with phi_g the report states in words (`claim`), nu_from* between nu and eps_Y
TREND_KEYS = ("nu", "eps_Y", "sigma_Y", "eps_peak", "eps_b", "overshoot")


def claim(rows) -> str:
    """Say plainly whether nu rises and eps_Y falls with phi_g at each P0, and the EFT's trend of
    eps_Y with nu beside the measured one (`granshear.analysis.trend_lines`, `eft_trend_lines`)."""
    from granshear.analysis import eft_trend_lines, trend_lines

    scan = sorted({k for r in rows for k in r if k.startswith("nu_from") and not k.endswith("_err")})
    keys = (TREND_KEYS[0], *scan, *TREND_KEYS[1:])
    return "; ".join(trend_lines(rows, keys) + eft_trend_lines(rows, EFT_POISSON))


def eft_eps_Y(nu, poisson=EFT_POISSON):
    """The power-law EFT's breaking strain eps_Y(nu) (`granshear.analysis.eft_breaking_points`)."""
    from granshear.analysis import eft_breaking_points

    return eft_breaking_points(nu, "eps_Y", poisson)


def _pyplot():
    """matplotlib's pyplot on the Agg backend (figures are written to files)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _by_p0(groups) -> list:
    """[(p0, that P0's (p0, phi_g) keys sorted by phi_g, random starts first)] for the keys of ``groups``, P0
    ascending."""
    return [(p0, sorted((k for k in groups if k[0] == p0), key=group_order)) for p0 in sorted({k[0] for k in groups})]


def _save(plt, fig, path: Path, dpi: int) -> Path:
    """Lay out, write and close ``fig``; returns ``path``."""
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def _colour(plt, i: int, n: int):
    """The colour of the i-th of n phi_g (viridis, the same in every figure)."""
    return plt.cm.viridis(i / max(n - 1, 1))


def plot(results, p, out: Path):
    from granshear.analysis import eft_breaking_points

    plt = _pyplot()

    panels = _by_p0(results)
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4.2), squeeze=False)
    for ax, (p0, keys) in zip(axes[0], panels):
        for i, k in enumerate(keys):
            r = results[k]
            c = _colour(plt, i, len(keys))
            ax.plot(r["strain"], r["stress"], color=c, label=f"$\\varphi_g$ = {phi_g_text(k[1])}")
            ax.fill_between(r["strain"], r["stress"] - r["sem"], r["stress"] + r["sem"], color=c, alpha=0.25, lw=0)
            if np.isfinite(r.get("eps_Y", np.nan)):
                ax.plot(r["eps_Y"], r["sigma_Y"], "o", mfc="none", color=c, ms=8)
            if np.isfinite(r.get("nu", np.nan)):
                sel = (r["strain"] >= p["eps_min"]) & (r["strain"] <= r.get("eps_Y", np.inf))
                if sel.sum() > 2:
                    x = r["strain"][sel]
                    a = np.exp(np.mean(np.log(np.maximum(r["stress"][sel], 1e-300)) - r["nu"] * np.log(x)))
                    ax.plot(x, a * x ** r["nu"], "--", color=c, lw=0.8)
        ax.set(xlabel="strain $\\epsilon$", ylabel="shear stress $\\sigma$ (units $k_v/D^3$)",
               title=f"$P_0$ = {p0:g}, N = {p['n']}")
        ax.legend(fontsize=8)
    f1 = _save(plt, fig, out / "fig3a_stress_strain.png", 120)

    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for j, (p0, keys) in enumerate(panels):
        nu = np.array([results[k]["nu"] for k in keys])
        nue = np.array([results[k]["nu_err"] for k in keys])
        for a, key, lab in ((ax[0], "eps_Y", "$\\epsilon_Y$"), (ax[1], "sigma_Y", "$\\sigma_Y$")):
            y = np.array([results[k][key] for k in keys])
            ye = np.array([results[k][f"{key}_err"] for k in keys])
            a.errorbar(nu, y, xerr=nue, yerr=ye, fmt="o-", color=f"C{j}", label=f"$P_0$ = {p0:g} (peak fit)")
            for k, x, yy in zip(keys, nu, y):
                if np.isfinite(x) and np.isfinite(yy):
                    a.annotate(phi_g_text(k[1]), (x, yy), fontsize=7, xytext=(3, 3), textcoords="offset points")
            if key == "eps_Y":  # where the peak fit fails: the maximum of the average curve (cruder)
                raw = np.array([results[k]["eps_peak"] if results[k].get("peak_method") == "raw max" else np.nan
                                for k in keys])
                if np.isfinite(raw).any():
                    a.plot(nu, raw, "o", mfc="none", color=f"C{j}", label=f"$P_0$ = {p0:g}, max of $\\bar\\sigma$")
                    for k, x, yy in zip(keys, nu, raw):
                        if np.isfinite(x) and np.isfinite(yy):
                            a.annotate(phi_g_text(k[1]), (x, yy), fontsize=7, xytext=(3, 3),
                                       textcoords="offset points")
            a.set(xlabel="$\\nu$", ylabel=lab)
            ok = np.isfinite(nu) & (nu > 0) & np.isfinite(y)
            if ok.sum() >= 2:
                # the EFT's shape eps_Y(nu) / sigma_Y(nu) at r ~ 1, scaled to these points (its units
                # are not the packing's): the sign and relative size of the trend are the prediction
                grid = np.linspace(nu[ok].min(), nu[ok].max(), 40)
                ek = "eps_Y" if key == "eps_Y" else "sigma_Y_over_G0"  # (sigma_Y: in units of the EFT's G0)
                f, fo = (eft_breaking_points(v, ek, EFT_POISSON) for v in (grid, nu[ok]))
                scale = np.sum(y[ok] * fo) / np.sum(fo ** 2)
                a.plot(grid, scale * f, ":", color=f"C{j}", lw=1.5,
                       label=f"EFT $\\mathfrak{{r}}$ = {EFT_POISSON:g} (shape; x{scale:.2g})")
    ax[0].legend(fontsize=7)
    ax[1].legend(fontsize=7)
    f2 = _save(plt, fig, out / "fig3b_yield_vs_nu.png", 120)

    f3 = plot_fig3c(fig3c_points([dict(P0=k[0], phi_g=k[1], **results[k]) for k in results], p["phi_mct"]),
                    p, out / "fig3c_delta_eps_Y.png")
    return [f1, f2, f3]


def fig3c_points(rows, phi_mct: float) -> list:
    """Fig. 3C's numbers per P0 (ascending) from table rows (P0, phi_g, eps_Y, eps_Y_err,
    eps_Y_sys, nu): Delta eps_Y = eps_Y - eps_Y(0) against Delta phi_g-hat = (phi_g -
    phi_MCT)/phi_MCT (`granshear.analysis.delta_eps_Y`: eps_Y(0) the linear inter-/extrapolation
    of the two phi_g closest to phi_MCT), each point's error its bootstrap error and eps_Y_sys in
    quadrature where eps_Y_sys is finite (``sys``: whether any was), ``eps_Y_ref`` with its own
    error ``eps_Y_ref_err`` (an offset common to the P0's points, not in their bars). A random
    start (phi_g None) has no Delta phi_g-hat: ``random`` = (Delta eps_Y, error) or None. The EFT
    (r = `EFT_POISSON`, near jamming: the smallest P0 only) at the measured nu of each group,
    scaled to the eps_Y values as in Fig. 3B (its strain unit is not the packing's) and shifted by
    its own value at Delta phi_g-hat = 0: ``eft`` = (dphi_hat, delta) over the groups with nu and
    eps_Y, ``eft_random``, ``eft_scale``. ``left``: phi_g without eps_Y (the peak fit failed)."""
    from granshear.analysis import delta_eps_Y

    def err(r):
        st, sy = float(r.get("eps_Y_err", math.nan)), float(r.get("eps_Y_sys", math.nan))
        return math.hypot(st, sy) if np.isfinite(sy) else st

    out = []
    p0s = sorted({float(r["P0"]) for r in rows})
    for p0 in p0s:
        mine = [r for r in rows if float(r["P0"]) == p0]
        ann = sorted((r for r in mine if r["phi_g"] is not None and np.isfinite(r["eps_Y"])), key=lambda r: r["phi_g"])
        rnd = [r for r in mine if r["phi_g"] is None and np.isfinite(r["eps_Y"])]
        left = [r["phi_g"] for r in mine if r["phi_g"] is not None and not np.isfinite(r["eps_Y"])]
        if not ann:
            out.append(dict(p0=p0, dphi_hat=np.array([]), delta=np.array([]), err=np.array([]), phi_g=[],
                            eps_Y_ref=math.nan, eps_Y_ref_err=math.nan, random=None, eft=None, eft_random=None,
                            eft_scale=math.nan, sys=False, left=left))
            continue
        pg = np.array([r["phi_g"] for r in ann], float)
        ey = np.array([r["eps_Y"] for r in ann], float)
        ee = np.array([err(r) for r in ann], float)
        d = delta_eps_Y(pg, ey, phi_mct, eps_Y_err=ee)
        w = _reference_weights((pg - phi_mct) / phi_mct)
        ref_err = float(np.sqrt(np.sum((w * np.nan_to_num(ee)) ** 2)))
        r0 = (float(rnd[0]["eps_Y"]) - d.eps_Y_ref, err(rnd[0])) if rnd else None
        eft = eft_r = None
        scale = math.nan
        nu = np.array([float(r.get("nu", math.nan)) for r in ann])
        if p0 == p0s[0]:
            f = eft_eps_Y(nu)
            ok = np.isfinite(f)
            if ok.sum() >= 2 and np.ptp(pg[ok]) > 0:
                scale = float(np.sum(ey[ok] * f[ok]) / np.sum(f[ok] ** 2))
                fe = delta_eps_Y(pg[ok], scale * f[ok], phi_mct)
                eft = (fe.dphi_hat, fe.delta_eps_Y)
                if rnd:
                    fr = eft_eps_Y(float(rnd[0].get("nu", math.nan)))[0]
                    eft_r = scale * fr - fe.eps_Y_ref if np.isfinite(fr) else None
        out.append(dict(p0=p0, dphi_hat=d.dphi_hat, delta=d.delta_eps_Y, err=d.delta_eps_Y_err,
                        phi_g=[float(x) for x in pg[np.argsort((pg - phi_mct) / phi_mct)]], eps_Y_ref=d.eps_Y_ref,
                        eps_Y_ref_err=ref_err, random=r0, eft=eft, eft_random=eft_r, eft_scale=scale,
                        sys=any(np.isfinite(float(r.get("eps_Y_sys", math.nan))) for r in ann + rnd), left=left))
    return out


def _reference_weights(x) -> np.ndarray:
    """The weights of eps_Y(0) = sum w_i eps_Y(x_i) in `granshear.analysis.delta_eps_Y`'s default
    reference (the point at x = 0, or the line through the two x closest to 0, at 0)."""
    x = np.asarray(x, float)
    w = np.zeros_like(x)
    order = np.argsort(np.abs(x))
    if x.size == 1 or np.isclose(x[order[0]], 0.0, atol=1e-12):
        w[order[0]] = 1.0
        return w
    i, j = order[:2]
    w[i], w[j] = x[j] / (x[j] - x[i]), -x[i] / (x[j] - x[i])
    return w


def fig3c_json(points) -> list:
    """`fig3c_points` as JSON-ready dicts (lists, None for NaN)."""
    def clean(v):
        if isinstance(v, np.ndarray):
            return [clean(x) for x in v.tolist()]
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        if isinstance(v, float) and not math.isfinite(v):
            return None
        return float(v) if isinstance(v, (np.floating, float)) else v

    return [{k: clean(v) for k, v in d.items()} for d in points]


def fig3c_table(points) -> list:
    """Report rows of Fig. 3C: P0, phi_g (random starts "none"), Delta phi_g-hat, Delta eps_Y with
    its error, and the EFT's Delta eps_Y where it is drawn."""
    out = []
    for d in points:
        eft = {} if d["eft"] is None else dict(zip(np.round(d["eft"][0], 12), d["eft"][1]))
        if d["random"] is not None:
            out.append({"P0": f"{d['p0']:g}", "φg": "none", "Δφ̂g": "–", "Δε_Y": pm(*d["random"]),
                        "EFT Δε_Y (scaled)": "–" if d["eft_random"] is None else f"{d['eft_random']:.4f}"})
        for x, y, e, pg in zip(d["dphi_hat"], d["delta"], d["err"], d["phi_g"]):
            fe = eft.get(round(float(x), 12))
            out.append({"P0": f"{d['p0']:g}", "φg": f"{pg:g}", "Δφ̂g": f"{x:.4f}", "Δε_Y": pm(y, e),
                        "EFT Δε_Y (scaled)": "–" if fe is None else f"{fe:.4f}"})
    return out


#: where Fig. 3C draws random starts: a panel of their own left of the phi_g axis (a broken axis)
RANDOM_PANEL = "random start"


def plot_fig3c(points, p, path: Path) -> Path:
    """Fig. 3C (`fig3c_points`): Delta eps_Y against Delta phi_g-hat per P0 (red near jamming,
    blue over-compressed, as the paper), error bars stat (+) sys, the scaled EFT line (dotted) of
    the near-jamming P0; random starts, which have no phi_g, in a narrow panel left of a broken
    axis (squares; the EFT's value there a cross)."""
    plt = _pyplot()
    rnd = any(d["random"] is not None for d in points)
    if rnd:
        fig, (axr, ax) = plt.subplots(1, 2, figsize=(6.6, 4), sharey=True, gridspec_kw=dict(width_ratios=[1, 5],
                                                                                          wspace=0.06))
    else:
        fig, ax = plt.subplots(figsize=(5.5, 4))
    for d in points:
        col = "C3" if d["p0"] < 1 else "C0"
        ref = ("" if not np.isfinite(d["eps_Y_ref"]) else
               f", $\\epsilon_Y(0)$ = {pm(d['eps_Y_ref'], d['eps_Y_ref_err'])}")
        if d["dphi_hat"].size:
            ax.errorbar(d["dphi_hat"], d["delta"], yerr=np.nan_to_num(d["err"]), fmt="o-", color=col, capsize=2,
                        label=f"athermal SS, $P_0$ = {d['p0']:g}{ref}")
        if d["eft"] is not None:
            ax.plot(*d["eft"], ":", color=col, lw=1.8,
                    label=f"EFT $\\mathfrak{{r}}$ = {EFT_POISSON:g}, $P_0$ = {d['p0']:g}, at the measured $\\nu$ "
                          f"(x{d['eft_scale']:.2g})")
        if rnd and d["random"] is not None:
            axr.errorbar([0.0], [d["random"][0]], yerr=[np.nan_to_num(d["random"][1])], fmt="s", color=col, capsize=2)
            if d["eft_random"] is not None:
                axr.plot([0.0], [d["eft_random"]], "x", color=col, ms=7)
    ax.axhline(0, color="k", lw=0.5)
    errs = "bootstrap ⊕ systematic" if any(d["sys"] for d in points) else "bootstrap"
    ax.set(xlabel="$\\Delta\\hat\\varphi_g = (\\varphi_g - \\varphi_{MCT})/\\varphi_{MCT}$",
           title=f"$\\varphi_{{MCT}}$ = {p['phi_mct']}, N = {p['n']}; errors: {errs}")
    if rnd:
        axr.axhline(0, color="k", lw=0.5)
        axr.set(xlim=(-1, 1), xticks=[0.0], xticklabels=[RANDOM_PANEL], ylabel="$\\Delta\\epsilon_Y$")
        axr.spines["right"].set_visible(False)
        ax.spines["left"].set_visible(False)
        ax.tick_params(left=False)
        kw = dict(transform=axr.transAxes, color="k", clip_on=False, lw=0.8)
        for yy in (0, 1):  # (the break marks)
            axr.plot([0.97, 1.03], [yy - 0.015, yy + 0.015], **kw)
            ax.plot([-0.006, 0.006], [yy - 0.015, yy + 0.015], transform=ax.transAxes, color="k", clip_on=False, lw=0.8)
    else:
        ax.set(ylabel="$\\Delta\\epsilon_Y$")
    ax.legend(fontsize=7)
    if not rnd:
        return _save(plt, fig, path, 120)
    fig.savefig(path, dpi=120, bbox_inches="tight")  # (tight_layout would undo the two panels' spacing)
    plt.close(fig)
    return path


#: the c values of Fig. S8 (sigma_Y = c sigma_max) and the x values of Fig. S7's inset
S8_C = (1.0, 0.98, 0.9, 0.8)
S7_X = (0.5, 0.6, 0.7, 0.8, 0.85, 0.9, 0.95)


def plot_s7_s8(results, p, out: Path) -> list:
    """Fig. S7: the average curves of every group on log-log axes with their fits sigma ~ eps^nu
    (window eps >= eps_min, sigma < x sigma_max), inset-like right panel nu(x) (`nu_vs_x`), per
    P0. Fig. S8: Delta eps_Y(Delta phi_g-hat) for c = 1, 0.98, 0.9, 0.8 (`yield_point` of each
    average curve; a c whose peak fit fails is left out of that line)."""
    plt = _pyplot()
    from granshear.analysis import delta_eps_Y, nu_vs_x, yield_point

    panels = _by_p0(results)
    fig, axes = plt.subplots(2, len(panels), figsize=(5.2 * len(panels), 8), squeeze=False)
    for j, (p0, keys) in enumerate(panels):
        top, bot = axes[0, j], axes[1, j]
        for i, k in enumerate(keys):
            r = results[k]
            col = _colour(plt, i, len(keys))
            e, sgm = np.asarray(r["strain"]), np.asarray(r["stress"])
            pos = (e > 0) & (sgm > 0)
            top.loglog(e[pos], sgm[pos], color=col, label=f"$\\varphi_g$ = {phi_g_text(k[1])}, $\\nu$ = {r['nu']:.2f}")
            if r.get("fit") is not None:
                lo, hi = r["fit"].eps_window
                xx = np.geomspace(lo, hi, 30)
                top.loglog(xx, r["fit"].predict(xx), "--", color="k", lw=0.8)
            dep = nu_vs_x(e, sgm, xs=S7_X, eps_min=p["eps_min"])
            bot.errorbar(dep.x, dep.nu, yerr=dep.nu_err, fmt="o-", color=col, ms=4, capsize=2,
                         label=f"$\\varphi_g$ = {phi_g_text(k[1])}")
        top.set(xlabel="strain $\\epsilon$", ylabel="$\\sigma$", title=f"Fig. S7: $P_0$ = {p0:g}, N = {p['n']} "
                f"(fits: $\\epsilon \\geq$ {p['eps_min']:g}, $\\sigma < {p['x']:g}\\,\\sigma_{{max}}$)")
        bot.set(xlabel="$x$ (window closes at $\\sigma < x\\,\\sigma_{max}$)", ylabel="$\\nu$ (fit error)")
        top.legend(fontsize=7)
        bot.legend(fontsize=7)
    f7 = _save(plt, fig, out / "figS7_nu_vs_x.png", 110)

    fig, ax = plt.subplots(figsize=(5.8, 4.2))
    for p0, keys in panels:
        for m, c in enumerate(S8_C):
            pg, ey = [], []
            for k in (k for k in keys if k[1] is not None):  # (random starts: no phi_g, see Fig. 3C)
                try:
                    ey.append(yield_point(results[k]["strain"], results[k]["stress"], c=c, n_boot=0).eps_Y)
                except ValueError:   # no peak / noise: this c has no yield point for that group
                    continue
                pg.append(k[1])
            if len(pg) >= 2:
                d = delta_eps_Y(np.array(pg), np.array(ey), p["phi_mct"])
                ax.plot(d.dphi_hat, d.delta_eps_Y, "os^v"[m] + "-", color="C3" if p0 < 1 else "C0", ms=5,
                        alpha=1.0 - 0.2 * m, label=f"$P_0$ = {p0:g}, c = {c:g}")
    ax.axhline(0, color="k", lw=0.5)
    ax.set(xlabel="$\\Delta\\hat\\varphi_g$", ylabel="$\\Delta\\epsilon_Y$", title="Fig. S8: dependence on c")
    ax.legend(fontsize=7, ncol=2)
    f8 = _save(plt, fig, out / "figS8_c_dependence.png", 110)
    return [f7, f8]


def plot_nu_window(results, p, out: Path) -> Path:
    """nu against phi_g for each start of the fit window (`nu_window_scan`), one panel per P0."""
    plt = _pyplot()

    panels = _by_p0(results)
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4), squeeze=False)
    starts = [(p["eps_min"], "nu"), *((e, f"nu_from{e:g}") for e in NU_WINDOW_STARTS)]
    for ax, (p0, keys) in zip(axes[0], panels):
        keys = [k for k in keys if k[1] is not None]  # (against phi_g: random starts have none; table.csv)
        for i, (e, col) in enumerate(starts):
            pg = np.array([k[1] for k in keys]) + (i - 1.5) * 1e-3  # (offsets: error bars apart)
            ax.errorbar(pg, [results[k][col] for k in keys], yerr=[results[k][f"{col}_err"] for k in keys],
                        fmt="o-", ms=4, capsize=2, label=f"window from $\\epsilon$ = {e:g}"
                        + (" (paper)" if col == "nu" else ""))
        ax.axhline(1, color="k", lw=0.5, ls=":")
        ax.set(xlabel="$\\varphi_g$", ylabel="$\\nu$ of the average curve", title=f"$P_0$ = {p0:g}, N = {p['n']}")
        ax.legend(fontsize=7)
    f = _save(plt, fig, out / "fig3e_nu_fit_window.png", 120)
    return f


def plot_pressure(groups, p, out: Path) -> Path:
    """P(eps) at constant volume, averaged over the samples of each group (log scale; shaded:
    SEM), one panel per P0: near jamming shear raises P by orders of magnitude from P0 (the
    dilatancy the paper names), and packings that unjam (P < `P_UNJAM`) show as dips."""
    plt = _pyplot()
    from granshear.analysis import P_UNJAM, average_curves

    panels = _by_p0(groups)
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4.2), squeeze=False)
    for ax, (p0, keys) in zip(axes[0], panels):
        for i, k in enumerate(keys):
            a = average_curves([(c[0], c[2]) for c in groups[k]])
            c = _colour(plt, i, len(keys))
            ax.plot(a.strain, a.mean, color=c, label=f"$\\varphi_g$ = {phi_g_text(k[1])} ({len(groups[k])} samples)")
            lo = np.maximum(a.mean - np.nan_to_num(a.sem), a.mean * 1e-3)
            ax.fill_between(a.strain, lo, a.mean + np.nan_to_num(a.sem), color=c, alpha=0.25, lw=0)
        ax.axhline(p0, color="k", lw=0.5, ls=":")
        if p0 < 1:
            ax.axhline(P_UNJAM, color="C3", lw=0.5, ls="--")
        ax.set(yscale="log", xlabel="strain $\\epsilon$", ylabel="pressure $P$ (units $k_v/D^3$)",
               title=f"constant volume, $P_0$ = {p0:g} (dotted), N = {p['n']}")
        ax.legend(fontsize=8)
    f = _save(plt, fig, out / "fig3d_pressure_strain.png", 120)
    return f


if __name__ == "__main__":
    from granshear.workflow import run_scene

    sys.exit(run_scene(main))
