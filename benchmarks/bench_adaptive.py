"""Adaptive, event-resolved AQS steps against the paper's fixed steps, side by side (issue 15).

One quenched packing (N, 3D, P0) is sheared to ``max_strain`` with fixed steps of 1e-4 and with
`aqs(..., step=1e-4, max_step=M)` for M in MAX_STEPS, in one process. Reported per variant:
accepted rows, minimisations (rejected trials included), FIRE iterations, wall seconds, events,
the stress drops larger than 1 % of max sigma and their strains, the unjamming strain (first
P < 1e-8) and max |sigma_adaptive - sigma_fixed| / max sigma at the shared strains.

    python benchmarks/bench_adaptive.py 128 1e-2 0.03      # N, P0, max_strain [seed]
Results: benchmarks/results/bench_adaptive_N<N>_P<P0>.json and .png (cost fractions).
"""
import json
import sys
import time
from pathlib import Path

import numpy as np

from granshear import shear
from granshear.packing import random_packing
from granshear.quench import quench

MAX_STEPS = (5e-4, 2e-3)
OUT = Path(__file__).parent / "results"


def main(argv):
    n, p0, emax = int(argv[0]), float(argv[1]), float(argv[2])
    seed = int(argv[3]) if len(argv) > 3 else 0
    q = quench(random_packing(n, 3, 0.62, seed=seed), p0)
    out = dict(n=n, p0=p0, max_strain=emax, seed=seed, phi_j=q.phi_j, step=1e-4,
               defaults=dict(grow_after=shear.ShearProtocol().grow_after, stress_drop=shear.ShearProtocol().stress_drop,
                             stress_atol=shear.ShearProtocol().stress_atol, work_rtol=shear.ShearProtocol().work_rtol,
                             work_atol=shear.ShearProtocol().work_atol))
    t = time.perf_counter()
    f = shear.aqs(q.packing, emax, 1e-4)
    smax = float(np.abs(f.stress).max())

    def drops(r):
        k = np.where(np.diff(r.stress) < -0.01 * smax)[0]
        return np.round(r.strain[k + 1], 6).tolist()

    def unjam(r):
        return float(r.strain[np.argmax(r.pressure < 1e-8)]) if np.any(r.pressure < 1e-8) else None

    out["fixed"] = dict(minimizations=int(f.n_steps), iterations=int(f.iterations.sum()),
                        seconds=time.perf_counter() - t, drops=drops(f), unjam=unjam(f))
    for ms in MAX_STEPS:
        t = time.perf_counter()
        a = shear.aqs(q.packing, emax, 1e-4, max_step=ms)
        fi = a.log["fine_index"]
        out[f"adaptive_{ms:g}"] = dict(
            rows=int(a.n_steps), minimizations=int(a.log["trials"].sum()),
            iterations=int(a.log["trial_iterations"].sum()), seconds=time.perf_counter() - t,
            events=int(a.log["event"].sum()), drops=drops(a), unjam=unjam(a),
            max_rel_dev=float(np.max(np.abs(a.stress - f.stress[fi])) / smax))
    OUT.mkdir(exist_ok=True)
    stem = f"bench_adaptive_N{n}_P{p0:g}"
    (OUT / f"{stem}.json").write_text(json.dumps(out, indent=1))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [k for k in out if k.startswith("adaptive_")]
    x = np.arange(len(keys))
    fig, ax = plt.subplots(figsize=(5, 3.2))
    for j, (col, lab) in enumerate((("minimizations", "minimisations"), ("iterations", "FIRE iterations"),
                                    ("seconds", "wall time"))):
        ax.bar(x + 0.27 * (j - 1), [out[k][col] / out["fixed"][col] for k in keys], 0.27, label=lab)
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xticks(x, [f"max_step {k.split('_')[1]}" for k in keys])
    ax.set_ylabel("adaptive / fixed 1e-4")
    ax.set_title(f"N = {n}, P0 = {p0:g}, eps <= {emax:g}")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(OUT / f"{stem}.png", dpi=120)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main(sys.argv[1:])
