"""Benchmark: the early stop of unjammed AQS states at N = 1000 (issue 14), side by side.

From one unjammed state (the N = 1000, P0 = 1e-2 packing of the fidelity atlas' cost column,
sheared with d_eps = 2e-3 to eps = 0.002: P ~ 1e-9), two AQS steps of 2e-3 with the paper's rule
(mean residual force < 1e-11, `halt_energy_per_particle` off) and with the early stop at E/N < 1e-20,
1e-16, 1e-13. Prints and writes benchmarks/results/bench_unjammed_stop.json: FIRE iterations, wall
time, P and sigma per step. Needs the atlas store (``bench_aqs_fidelity.py cost1000``).

    python benchmarks/bench_unjammed_stop.py
"""
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main():
    from granshear.shear import aqs
    from granshear.store import Store

    src = ROOT / "benchmarks" / "results" / "aqs_fidelity" / "n1000" / "P0.01_fire_d0.002_t1e-11.h5"
    if not src.exists():
        sys.exit(f"error: {src} is missing: run `python benchmarks/bench_aqs_fidelity.py cost1000` first")
    st = Store(src, create=False)
    pk = st.read_run_packing("seg0", "final")
    st.close()
    rows = []
    for h in (-1.0, 1e-20, 1e-16, 1e-13):
        t0 = time.perf_counter()
        r = aqs(pk, 0.006, 2e-3, k_v=1e3, halt_energy_per_particle=h)
        rows.append(dict(halt=h, strain=r.strain.tolist(), pressure=r.pressure.tolist(), stress=r.stress.tolist(),
                         iterations=r.iterations.tolist(), wall=r.log["wall_time"].tolist(),
                         total=time.perf_counter() - t0))
        print(rows[-1], flush=True)
    out = ROOT / "benchmarks" / "results" / "bench_unjammed_stop.json"
    out.write_text(json.dumps(dict(description=__doc__.splitlines()[0], n=pk.n, rows=rows), indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
