"""Benchmark: what the quench's checkpoints cost, and what they change.

A checkpoint every K minimisations (`granshear.quench.quench(checkpoint_every=K, store=...)`)
stores the log, the packing and the protocol's state, and reopens LAMMPS from that packing (so
that a resume is exact). Side by side in one run, same starts: no checkpoints, and K = 50, 10,
1, each with a store. Reported per interval: wall time per quench and per minimisation, the
overhead per checkpoint against the plain quench (seconds), and phi_j and the pressure reached.
The reopening changes the round-off that the jamming search amplifies, so the interval is part
of a quench's identity: phi_j differs between intervals by as much as between nearby paths,
which the table shows against the spread of phi_j over seeds.

Writes benchmarks/results/bench_quench_checkpoints.json and .png.

    python benchmarks/bench_quench_checkpoints.py                # N = 128, 3 seeds
    python benchmarks/bench_quench_checkpoints.py --n 1000 --seeds 2
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from granshear.packing import random_packing
from granshear.quench import quench
from granshear.store import Store

OUT = Path(__file__).parent / "results"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=128)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--p0", type=float, default=1e-2)
    ap.add_argument("--phi-start", type=float, default=0.62)
    ap.add_argument("--intervals", default="none,50,10,1", help="comma-separated; none = no checkpoints")
    ap.add_argument("--out", default=str(OUT / "bench_quench_checkpoints"))
    a = ap.parse_args(argv)
    intervals = [None if x.strip().lower() == "none" else int(x) for x in a.intervals.split(",")]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(a.seeds):
            start = random_packing(a.n, 3, a.phi_start, seed=seed)
            for k in intervals:  # (interleaved per seed: the machine's load falls on every interval alike)
                st = Store(Path(tmp) / f"s{seed}_{k}.h5")
                kw = {} if k is None else dict(checkpoint_every=k)
                t = time.perf_counter()
                r = quench(start, a.p0, store=st, **kw)
                wall = time.perf_counter() - t
                rows.append(dict(seed=seed, interval=k, wall=wall, n_min=r.n_minimizations, phi_j=r.phi_j,
                                 pressure=r.pressure, per_min=wall / r.n_minimizations,
                                 checkpoints=0 if k is None else r.n_minimizations // k))
                print(f"seed {seed} K = {k}: {wall:.2f} s, {r.n_minimizations} minimisations, phi_j = {r.phi_j:.6f}",
                      flush=True)
    summary = []
    for k in intervals:
        rk = [r for r in rows if r["interval"] == k]
        over = []
        for r in rk:
            base = next(b for b in rows if b["seed"] == r["seed"] and b["interval"] is None)
            if r["checkpoints"]:
                # overhead per checkpoint: the wall time beyond the plain quench's pace per minimisation
                over.append((r["wall"] - base["per_min"] * r["n_min"]) / r["checkpoints"])
        summary.append(dict(interval=k, wall_mean=float(np.mean([r["wall"] for r in rk])),
                            per_min_mean=float(np.mean([r["per_min"] for r in rk])),
                            seconds_per_checkpoint=float(np.mean(over)) if over else None,
                            phi_j=[r["phi_j"] for r in rk]))
    spread = float(np.std([r["phi_j"] for r in rows if r["interval"] is None], ddof=1)) if a.seeds > 1 else None
    dphi = [abs(r["phi_j"] - next(b["phi_j"] for b in rows if b["seed"] == r["seed"] and b["interval"] is None))
            for r in rows if r["interval"] is not None]
    res = dict(n=a.n, p0=a.p0, phi_start=a.phi_start, rows=rows, summary=summary, phi_j_spread_over_seeds=spread,
               phi_j_change_by_interval_max=float(max(dphi)) if dphi else None)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(res, indent=1))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(9, 3.6))
    labels = ["none" if s["interval"] is None else str(s["interval"]) for s in summary]
    ax[0].bar(labels, [s["per_min_mean"] * 1e3 for s in summary])
    ax[0].set(xlabel="checkpoint every K minimisations", ylabel="ms per minimisation",
              title=f"cost, N = {a.n}")
    for s, lab in zip(summary, labels):
        ax[1].plot([lab] * len(s["phi_j"]), s["phi_j"], "o")
    ax[1].set(xlabel="checkpoint every K", ylabel=r"$\phi_j$", title="what the interval changes (per seed)")
    fig.tight_layout()
    fig.savefig(out.with_suffix(".png"), dpi=120)
    for s in summary:
        print(s["interval"], f"{s['per_min_mean'] * 1e3:.1f} ms/minimisation",
              "" if s["seconds_per_checkpoint"] is None else f"{s['seconds_per_checkpoint']:.3f} s/checkpoint")
    print("phi_j spread over seeds", spread, "largest change by an interval", res["phi_j_change_by_interval_max"])
    return res


if __name__ == "__main__":
    main()
