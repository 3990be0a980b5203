"""Make (once) the quenched start packings of benchmarks/bench_minimisers.py and cache them as
.npz under runs/minimisers_cache/ (gitignored): random 3D packing at phi = 0.62, quenched with the
paper's protocol (granshear.quench, FIRE) to P0. Usage: python benchmarks/make_minimiser_packings.py N P0 [seed] [d]
"""
import sys
import time
from pathlib import Path

import numpy as np

from granshear.packing import random_packing
from granshear.quench import quench

CACHE = Path(__file__).resolve().parents[1] / "runs" / "minimisers_cache"


def path_of(n, p0, seed=0, d=3):
    return CACHE / f"q_n{n}_d{d}_p{p0:g}_s{seed}.npz"


def make(n, p0, seed=0, d=3, **kw):
    """Quenched to p0 (the paper's protocol); for p0 >= 1 a random packing minimised at
    phi = 0.676 instead (P ~ 10 at N = 256-1000, 3D): the quench's 1e-5 compression steps from
    phi_j to P0 = 10 take longer than this benchmark's budget on the shared machine."""
    out = path_of(n, p0, seed, d)
    if out.exists():
        return out
    CACHE.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    if p0 >= 1:
        from granshear.lammps_runtime import FireParams, LammpsSession
        with LammpsSession(random_packing(n, d, 0.676, seed=seed)) as s:
            s.minimize(FireParams())
            p = s.packing()
            P = s.pressure()
        np.savez(out, positions=p.positions, diameters=p.diameters, box=p.box, tilt=p.tilt, d=p.d, phi_j=np.nan,
                 pressure=P, wall=time.time() - t0)
        print(f"{out.name}: random packing minimised at phi 0.676: P {P:.4e} {time.time() - t0:.0f} s", flush=True)
        return out
    r = quench(random_packing(n, d, 0.62 if d == 3 else 0.80, seed=seed), p0, **kw)
    p = r.packing
    np.savez(out, positions=p.positions, diameters=p.diameters, box=p.box, tilt=p.tilt, d=p.d,
             phi_j=r.phi_j, pressure=r.pressure, wall=time.time() - t0, n_rattlers=r.n_rattlers,
             iterations=r.iterations, n_minimizations=r.n_minimizations)
    print(f"{out.name}: phi_j {r.phi_j:.5f} P {r.pressure:.4e} rattlers {r.n_rattlers} "
          f"{r.n_minimizations} minimisations {r.iterations} iterations {time.time() - t0:.0f} s", flush=True)
    return out


if __name__ == "__main__":
    a = sys.argv[1:]
    make(int(a[0]), float(a[1]), int(a[2]) if len(a) > 2 else 0, int(a[3]) if len(a) > 3 else 3)
