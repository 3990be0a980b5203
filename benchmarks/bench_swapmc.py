"""Benchmark: swap Monte Carlo speed and the speed-up of swap.

1. Attempted moves per second per core (CPU time of this process, so other jobs on the machine
   count less) for N = 1000 and 8000 at phi = 0.55 and 0.62: displacement only, swap only and
   the production mix (20 % swaps), numba kernel vs the plain numpy reference of the same
   algorithm (`granshear.swapmc.reference`). Target: >= 5e6 moves/s for N = 1000, phi = 0.55.
   ``skin``: the same three rates against the Verlet skin (N = 1000, phi = 0.55).
2. tau_alpha (F_s(k_peak, t) = 1/e, sweeps), N = 500, at phi = 0.55 ... 0.62 (`TAU_PLAN`):
   swap (swap_fraction 0.2, restricted to |D_i - D_j| < 0.2) equilibrated from the grown state,
   then from its final state unrestricted swap and no swap (a lower bound where F_s never fell
   below 1/e); ratio and chart. One job per phi: ``bench_swapmc.py tau --phi 0.60``.
3. Cost to equilibrate N = 1000 at phi_g = 0.62: ``bench_swapmc.py cost [--stop-after S]
   [--resume]`` (checkpointed in runs/, so it can run in pieces of < 15 min).

Writes benchmarks/results/bench_swapmc.json (merged), bench_swapmc.csv (speed),
bench_swapmc_tau_<phi>.json, bench_swapmc_cost.json and bench_swapmc_{speed,dynamics,tau}.png;
``charts`` redraws from the stored results.
"""
from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path

import numpy as np

from granshear.swapmc import MCState, equilibrate, grow, tuned_run
from granshear.swapmc.reference import XoshiroPy, run_moves_numpy

OUT = Path(__file__).parent / "results"


def speed(ns, phis, moves, ref_moves):
    rows = []
    for n in ns:
        for phi in phis:
            p = grow(n, 3, phi, seed=1)
            st = MCState.from_packing(p, seed=2)
            delta = tuned_run(st, 100)
            for kind, sf in (("displacement", 0.0), ("swap", 1.0), ("mix 20% swap", 0.2)):
                st.run(n * 5, delta, sf)  # warm
                c0 = st.counts.copy()
                t = time.process_time()
                st.run(moves, delta, sf)
                dt = time.process_time() - t
                c = st.counts - c0
                xd = st.xd.copy()
                rng = XoshiroPy(st.rng)
                cr = np.zeros(5, np.int64)
                t = time.process_time()
                run_moves_numpy(xd, st.box, 3, rng, ref_moves, delta, sf, cr)
                dtr = time.process_time() - t
                row = dict(n=n, phi=phi, kind=kind, delta=delta, numba_moves_per_s=moves / dt,
                           numpy_moves_per_s=ref_moves / dtr, speedup=(moves / dt) / (ref_moves / dtr),
                           acc_disp=float(c[1] / c[0]) if c[0] else None,
                           acc_swap=float(c[3] / c[2]) if c[2] else None, refresh_per_move=float(c[4] / moves),
                           mean_list_a=float(st.nna.mean()), mean_list_b=float(st.nn.mean()))
                rows.append(row)
                print(f"N={n:5d} phi={phi:.2f} {kind:13s} numba {row['numba_moves_per_s']:.3g}/s  numpy "
                      f"{row['numpy_moves_per_s']:.3g}/s  x{row['speedup']:.0f}", flush=True)
    return rows


def skin_scan(n, phi, skins, moves):
    """Moves/s (CPU time) of the three move kinds against the Verlet skin, one state, one run:
    the chain is the same for every skin (tested), only the cost moves (list refreshes vs list
    length)."""
    from granshear.swapmc.state import DEFAULT_SKIN

    p = grow(n, 3, phi, seed=1)
    rows = []
    for skin in skins:
        st = MCState.from_packing(p, seed=2, skin=skin)
        delta = tuned_run(st, 100)
        row = dict(n=n, phi=phi, skin=float(st.skin), default=bool(abs(skin - DEFAULT_SKIN) < 1e-12))
        for kind, sf in (("displacement", 0.0), ("swap", 1.0), ("mix", 0.2)):
            st.run(n * 5, delta, sf)
            c0 = st.counts.copy()
            t = time.process_time()
            st.run(moves, delta, sf)
            row[kind] = moves / (time.process_time() - t)
            row[f"refresh_per_move_{kind}"] = float((st.counts - c0)[4] / moves)
        row["mean_list_a"], row["mean_list_b"] = float(st.nna.mean()), float(st.nn.mean())
        rows.append(row)
        print(f"skin {row['skin']:.2f}: displacement {row['displacement']:.3g}/s swap {row['swap']:.3g}/s "
              f"mix {row['mix']:.3g}/s (lists A {row['mean_list_a']:.1f}, B {row['mean_list_b']:.1f})", flush=True)
    return rows


#: per phi: (tune sweeps, production sweeps with swap, production sweeps without swap), N = 500.
#: Tuning runs with (restricted) swaps from the grown state and must last several tau_alpha^swap
#: (checked: Z and tau_alpha of the production agree with a second production run).
TAU_PLAN = {0.55: (20_000, 20_000, 60_000), 0.58: (50_000, 50_000, 300_000),
            0.60: (100_000, 150_000, 1_000_000), 0.61: (150_000, 200_000, 1_000_000),
            0.62: (150_000, 400_000, 1_000_000)}
SWAP_WINDOW = 0.2


def dynamics(n, phi, plan, window=SWAP_WINDOW):
    """tau_alpha at one phi: restricted swap (window), unrestricted swap and no swap, the last two
    started from the final state of the first (equilibrated), all at the same tuned delta rule."""
    tune, s_swap, s_noswap = plan
    runs = {}
    t0 = time.perf_counter()
    r = equilibrate(n, 3, phi, s_swap, seed=3, swap_fraction=0.2, swap_window=window, tune_sweeps=tune)
    runs["swap_window"] = (r, time.perf_counter() - t0)
    for name, kw, sw in (("swap_unrestricted", dict(swap_fraction=0.2), s_swap),
                         ("noswap", dict(swap_fraction=0.0), s_noswap)):
        t0 = time.perf_counter()
        q = equilibrate(n, 3, phi, sw, seed=4, packing=r.packing, tune_sweeps=200, **kw)
        runs[name] = (q, time.perf_counter() - t0)
    row = dict(n=n, phi=phi, swap_window=window, tune_sweeps=tune)
    curves = {}
    for name, (q, wall) in runs.items():
        fin = bool(np.isfinite(q.tau_alpha))
        row[name] = dict(sweeps=q.sweeps, tau=q.tau_alpha if fin else None,
                         tau_lower_bound=None if fin else float(q.t[-1]), fs_last=float(q.fs[-1]),
                         n_tau=q.n_tau, z=q.compressibility, z_err=q.compressibility_error, acc=q.acceptance,
                         delta=q.delta, wall=wall)
        curves[name] = dict(t=q.t.tolist(), msd=q.msd.tolist(), fs=q.fs.tolist())
    row["z_bmcsl"] = r.reference_z
    ts, tn = row["swap_window"]["tau"], row["noswap"]["tau"]
    row["ratio"] = tn / ts if (ts and tn) else None
    row["ratio_lower_bound"] = (row["noswap"]["tau_lower_bound"] / ts) if (ts and not tn) else None
    tu = row["swap_unrestricted"]["tau"]
    row["ratio_unrestricted"] = tn / tu if (tu and tn) else None
    print(f"phi={phi:.3f} tau swap(window {window}) {ts}  swap(unrestricted) {tu}  no swap {tn} "
          f"(bound {row['noswap']['tau_lower_bound']})  ratio {row['ratio']} (>= {row['ratio_lower_bound']})  "
          f"Z={r.compressibility:.3f}+-{r.compressibility_error:.3f} (BMCSL {r.reference_z:.3f})", flush=True)
    return row, curves


COST = dict(n=1000, phi=0.62, sweeps=800_000, tune_sweeps=150_000, seed=11, swap_window=SWAP_WINDOW,
            max_lag=200_000)


def cost(store_path, stop_after=None, resume=False):
    """Equilibrate N = 1000 at phi_g = 0.62 (restricted swap), checkpointed so it can be run in
    pieces (``stop_after``, ``resume``). Returns the summary, or None if stopped early."""
    c = COST
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    r = equilibrate(c["n"], 3, c["phi"], c["sweeps"], seed=c["seed"], swap_fraction=0.2, swap_window=c["swap_window"],
                    tune_sweeps=c["tune_sweeps"], max_lag=c["max_lag"], store=store_path, run_name="g062",
                    checkpoint_every=10_000, resume=resume, overwrite=not resume, stop_after=stop_after)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - cpu0
    print(f"cost: complete={r.complete} wall {wall:.0f} s, cpu {cpu:.0f} s this piece", flush=True)
    if not r.complete:
        return None
    total = c["sweeps"] + c["tune_sweeps"]
    out = dict(COST, tau_alpha=r.tau_alpha, n_tau=r.n_tau, lasted_many_tau=r.lasted_many_tau,
               z=r.compressibility, z_err=r.compressibility_error, z_bmcsl=r.reference_z, acceptance=r.acceptance,
               delta=r.delta, k_peak=r.k_peak, t=r.t.tolist(), fs=r.fs.tolist(), msd=r.msd.tolist(),
               total_sweeps=total)
    return out


def noswap_classes(store_path, sweeps=400_000, k=7.46, seed=77):
    """No-swap F_s(k, t) at N = 1000, phi = 0.62 from the equilibrated final state of `cost`, for
    all particles and for the small / middle / large diameter thirds (D < 0.85, < 1.1, >= 1.1),
    averaged over 3 origins (0, sweeps/4, sweeps/2): a lower bound on tau_alpha^noswap and a check
    for small-particle decoupling."""
    from granshear.store import Store
    from granshear.swapmc.diagnostics import log_lags

    st = MCState.from_packing(Store(store_path).read_packing("g062"), seed=seed)
    delta = tuned_run(st, 200, swap_fraction=0.0)
    lags = log_lags(sweeps, 8)
    origins = [0, sweeps // 4, sweeps // 2]
    times = sorted(set([o + int(l) for o in origins for l in lags if o + l <= sweeps + sweeps // 2] + origins))
    d0 = st.diameters.copy()
    cls = [d0 < 0.85, (d0 >= 0.85) & (d0 < 1.1), d0 >= 1.1]
    pos0, acc, t = {}, {}, 0
    for tt in times:
        st.run((tt - t) * st.n, delta, 0.0)
        t = tt
        x = st.positions.copy()
        if tt in origins:
            pos0[tt] = x
        for o, x0 in pos0.items():
            if tt > o:
                f = np.sinc(k * np.linalg.norm(x - x0, axis=1) / np.pi)
                acc.setdefault(tt - o, []).append([f.mean()] + [f[c].mean() for c in cls])
    out = dict(k=k, sweeps=sweeps, fractions=[float(c.mean()) for c in cls], lags=[int(l) for l in lags if l in acc],
               fs=[np.mean(acc[l], 0).tolist() for l in lags if l in acc])
    print(f"no swap N=1000 phi=0.62: F_s(all, small, mid, large) at {out['lags'][-1]} sweeps = "
          f"{np.round(out['fs'][-1], 3)}", flush=True)
    return out


def charts(speed_rows, dyn_rows, curves, cost_row=None):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if speed_rows:
        fig, ax = plt.subplots(figsize=(8, 4))
        labels = [f"N={r['n']}\nphi={r['phi']}\n{r['kind'].split()[0]}" for r in speed_rows]
        x = np.arange(len(speed_rows))
        ax.bar(x - 0.2, [r["numba_moves_per_s"] for r in speed_rows], 0.4, label="numba kernel")
        ax.bar(x + 0.2, [r["numpy_moves_per_s"] for r in speed_rows], 0.4, label="numpy reference")
        ax.axhline(5e6, color="k", ls="--", lw=0.8, label="target 5e6")
        ax.set_yscale("log")
        ax.set_xticks(x, labels, fontsize=6)
        ax.set_ylabel("attempted moves / s / core")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(OUT / "bench_swapmc_speed.png", dpi=130)

    fig, axs = plt.subplots(1, 2, figsize=(10, 3.8))
    for i, (phi, c) in enumerate(sorted(curves.items())):
        col = f"C{i}"
        for kind, ls in (("swap_window", "-"), ("noswap", "--")):
            t, msd, fs = c[kind]["t"], c[kind]["msd"], c[kind]["fs"]
            axs[0].loglog(t, msd, ls, color=col, label=f"phi={phi} {kind}")
            axs[1].semilogx(t, fs, ls, color=col, label=f"phi={phi} {kind}")
    if cost_row:
        axs[1].semilogx(cost_row["t"], cost_row["fs"], "k-", lw=2, label="N=1000 phi=0.62 swap")
        axs[0].loglog(cost_row["t"], cost_row["msd"], "k-", lw=2)
    axs[1].axhline(np.exp(-1), color="k", lw=0.5)
    for ax, lab in zip(axs, ("MSD (mean diameters^2)", "F_s(k_peak, t)")):
        ax.set_xlabel("t (sweeps)")
        ax.set_ylabel(lab)
    axs[1].legend(fontsize=5)
    fig.tight_layout()
    fig.savefig(OUT / "bench_swapmc_dynamics.png", dpi=130)

    fig, ax = plt.subplots(figsize=(4.8, 3.8))
    dyn_rows = sorted(dyn_rows, key=lambda r: r["phi"])
    ph = [r["phi"] for r in dyn_rows]
    for key, mk, lab in (("swap_window", "o-", f"swap, |D_i-D_j| < {SWAP_WINDOW}"),
                         ("swap_unrestricted", "d:", "swap, any pair"), ("noswap", "s--", "no swap")):
        ax.semilogy(ph, [r[key]["tau"] if r[key]["tau"] else np.nan for r in dyn_rows], mk, label=lab)
    lb = [(r["phi"], r["noswap"]["tau_lower_bound"]) for r in dyn_rows if r["noswap"]["tau_lower_bound"]]
    if lb:
        ax.semilogy(*zip(*lb), "^", color="C2", label="no swap: lower bound")
    ax.axvline(0.594, color="k", lw=0.5, ls=":")
    ax.text(0.5945, ax.get_ylim()[0] * 2, "phi_MCT", fontsize=6)
    ax.set_xlabel("phi")
    ax.set_ylabel("tau_alpha (sweeps)")
    ax.set_title("N = 500", fontsize=8)
    ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(OUT / "bench_swapmc_tau.png", dpi=130)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("section", choices=("speed", "skin", "tau", "cost", "classes", "charts", "quick"),
                    help="speed: moves/s; tau: tau_alpha with/without swap at --phi (one job per phi); "
                         "cost: N=1000 phi_g=0.62 (resumable pieces); charts: merge results, draw; "
                         "quick: reduced everything (development)")
    ap.add_argument("--phi", type=float, nargs="*", default=sorted(TAU_PLAN))
    ap.add_argument("--n", type=int, default=500)
    ap.add_argument("--store", default="runs/bench_swapmc_g062.h5")
    ap.add_argument("--stop-after", type=int, default=None)
    ap.add_argument("--resume", action="store_true")
    a = ap.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    res_path = OUT / "bench_swapmc.json"
    res = json.loads(res_path.read_text()) if res_path.exists() else {}
    t0 = time.perf_counter()
    if a.section == "quick":
        sp = speed([1000], [0.55], 500_000, 2000)
        dynamics(300, 0.58, (2000, 2000, 2000))
        print(f"quick: {time.perf_counter() - t0:.0f} s (nothing written)")
        return
    if a.section == "speed":
        res["speed"] = speed([1000, 8000], [0.55, 0.62], 4_000_000, 3000)
        with open(OUT / "bench_swapmc.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(res["speed"][0].keys()))
            w.writeheader()
            w.writerows(res["speed"])
    elif a.section == "skin":
        res["skin"] = skin_scan(1000, 0.55, (0.3, 0.4, 0.5, 0.6, 0.7), 3_000_000)
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5, 3.5))
        sk = [r["skin"] for r in res["skin"]]
        for kind in ("displacement", "swap", "mix"):
            ax.plot(sk, [r[kind] for r in res["skin"]], "o-", label=kind)
        ax.axhline(5e6, color="k", ls="--", lw=0.8, label="target 5e6")
        ax.set_xlabel("Verlet skin (mean diameters)")
        ax.set_ylabel("attempted moves / s / core")
        ax.set_title("N = 1000, phi = 0.55", fontsize=9)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(OUT / "bench_swapmc_skin.png", dpi=130)
    elif a.section == "tau":
        for phi in a.phi:
            row, curves = dynamics(a.n, phi, TAU_PLAN[phi])
            (OUT / f"bench_swapmc_tau_{phi:.3f}.json").write_text(json.dumps(dict(row=row, curves=curves),
                                                                              default=float))
    elif a.section == "cost":
        Path(a.store).parent.mkdir(parents=True, exist_ok=True)
        out = cost(a.store, a.stop_after, a.resume)
        if out is not None:
            (OUT / "bench_swapmc_cost.json").write_text(json.dumps(out, default=float))
    elif a.section == "classes":
        res["noswap_classes_n1000_phi062"] = noswap_classes(a.store)
    if a.section in ("tau", "cost", "charts"):
        rows, curves = [], {}
        for f in sorted(OUT.glob("bench_swapmc_tau_*.json")):
            d = json.loads(f.read_text())
            rows.append(d["row"])
            curves[d["row"]["phi"]] = d["curves"]
        cpath = OUT / "bench_swapmc_cost.json"
        co = json.loads(cpath.read_text()) if cpath.exists() else None
        res["tau"] = rows
        res["cost_n1000_phi062"] = {k: v for k, v in (co or {}).items() if k not in ("t", "fs", "msd")}
        if rows:
            charts(res.get("speed"), rows, curves, co)
    res["note"] = "moves/s from process CPU time (one core); tau in sweeps of N attempted moves"
    res_path.write_text(json.dumps(res, indent=1, default=float))
    print(f"{a.section}: {time.perf_counter() - t0:.0f} s; wrote {OUT}/bench_swapmc*")


if __name__ == "__main__":
    main()
