"""Benchmark (issue 14): the cost of one preconditioned L-BFGS iteration at N = 1000 and what the
factorisation backend and the memory do to it, side by side on the same AQS steps.

A chain of AQS steps (affine shear of ``--step`` in the xy plane, then minimisation to a mean
residual force of tol/2 = 5e-12 on the contact model, as ``minimizer="plbfgs"`` does before LAMMPS
certifies the state) on a quenched 3D packing from runs/minimiser_cache/
(benchmarks/make_minimiser_packings.py). At every step the SAME affinely strained state is
minimised by each variant (solver x memory); the chain follows the first variant (the shipped
one before this benchmark: SuperLU, memory 100). No LAMMPS: this isolates the minimiser.

Per step and variant: iterations, force evaluations, wall time, the time in the solves with P and
in the two-loop recursion, the longest plateau (iterations without a 10x fall of the best mean
force: what a stall criterion must allow), and the distance of the minimum from the first variant's
(largest non-rattler displacement after removing the mean translation, relative energy
difference; the chain does not wrap positions, so no minimum images are needed). A
preconditioner is handed on between the steps of one variant, as in a LAMMPS
session. Writes benchmarks/results/bench_plbfgs_solvers.json (merged per case) and .png.

Section ``solves``: the factorisation and one solve with P alone, per backend (and qdldl, an
LDL^T, where installed), on the quenched packings.

Usage: python benchmarks/bench_plbfgs_solvers.py run --n 1000 --p0 1e-2 --steps 6
       python benchmarks/bench_plbfgs_solvers.py solves
       python benchmarks/bench_plbfgs_solvers.py plot
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from make_minimiser_packings import make  # noqa: E402

import granshear.plbfgs as pl  # noqa: E402
from granshear.contacts import rattlers  # noqa: E402
from granshear.newton import ContactModel  # noqa: E402

OUT = Path(__file__).resolve().parent / "results" / "bench_plbfgs_solvers.json"
VARIANTS = {   # name -> keyword arguments of plbfgs_minimize
    "superlu m100": dict(solver="superlu", memory=100),
    "cholmod m100": dict(solver="cholmod", memory=100),
    "cholmod m50": dict(solver="cholmod", memory=50),
    "cholmod m20": dict(solver="cholmod", memory=20),
    "cholmod m10": dict(solver="cholmod", memory=10),
    "cholmod m20 r500": dict(solver="cholmod", memory=20, refresh=500),
    "cholmod m50 r500": dict(solver="cholmod", memory=50, refresh=500),
    "cholmod m10 r500": dict(solver="cholmod", memory=10, refresh=500),
}


def longest_plateau(trace, factor=10.0) -> int:
    """The most iterations in a row in which the best mean force so far did not fall by
    ``factor`` (what a stall criterion "no factor-x progress in k iterations" must exceed)."""
    best, since, worst = float("inf"), 0, 0
    anchor = float("inf")
    for k, f in enumerate(trace):
        best = min(best, f)
        if best < anchor / factor:
            anchor, since = best, k
        worst = max(worst, k - since)
    return int(worst)


class _Timed:
    """Wraps a factorisation and the two-loop functions to time them (seconds summed)."""

    def __init__(self):
        self.solve = self.loop = 0.0

    def install(self):
        orig_factor, orig_first, orig_second = pl.factorize, pl._two_loop_first, pl._two_loop_second
        timer = self

        def factorize(P, solver="cholmod"):
            f = orig_factor(P, solver)
            inner = f.solve

            def solve(b):
                t = time.perf_counter()
                r = inner(b)
                timer.solve += time.perf_counter() - t
                return r

            f.solve = solve
            return f

        def timed(fn):
            def g(*a):
                t = time.perf_counter()
                r = fn(*a)
                timer.loop += time.perf_counter() - t
                return r
            return g

        pl.factorize, pl._two_loop_first, pl._two_loop_second = factorize, timed(orig_first), timed(orig_second)
        return orig_factor, orig_first, orig_second

    @staticmethod
    def uninstall(orig):
        pl.factorize, pl._two_loop_first, pl._two_loop_second = orig


def run(n, p0, steps, step, seed=0, variants=None):
    z = np.load(make(n, p0, seed))
    d = int(z["d"])
    x = z["positions"].astype(float)
    cell = np.diag(z["box"]).astype(float)
    names = list(variants or VARIANTS)
    precond = {v: None for v in names}
    timers = {v: _Timed() for v in names}   # one per variant: a handed-on factorisation keeps its timer
    rows = []
    for v in names:   # compile the numba kernels outside the timings
        pl.plbfgs_minimize(ContactModel(z["diameters"], cell, k_v=1e3, skin=0.1), x, ftol=1e-6, max_iter=3,
                            solver=VARIANTS[v]["solver"])
    for k in range(steps):
        cell = cell.copy()
        cell[1, 0] += step * cell[1, 1]         # xy tilt: the second lattice vector leans along x
        x = x.copy()
        x[:, 0] += step * x[:, 1]               # the affine step of the positions
        ref = None
        for v in names:
            m = ContactModel(z["diameters"], cell, k_v=1e3, skin=0.1)
            timer = timers[v]
            orig = timer.install()
            s0, l0 = timer.solve, timer.loop
            trace = []
            t0 = time.perf_counter()
            try:
                o = pl.plbfgs_minimize(m, x, ftol=5e-12, mu=1e-3, grow=1e-3, max_iter=20_000, trace=trace,
                                       precond=precond[v], **{"refresh": 200, **VARIANTS[v]})
            finally:
                _Timed.uninstall(orig)
            wall = time.perf_counter() - t0
            solve_s, loop_s = timer.solve - s0, timer.loop - l0
            precond[v] = o.precond
            U, _, c = m.evaluate(o.x)
            rat = rattlers(c, d)
            row = dict(n=n, p0=p0, d=d, step_index=k, strain=(k + 1) * step, variant=v, converged=bool(o.converged),
                       reason=o.reason, iterations=int(o.iterations), evaluations=int(o.evaluations),
                       factorizations=int(o.factorizations), wall=wall, solve_s=solve_s, two_loop_s=loop_s,
                       ms_per_iteration=1e3 * wall / max(o.iterations, 1), energy=float(U),
                       mean_force=float(o.mean_force), plateau=longest_plateau(trace),
                       plateau_100=longest_plateau(trace, 100.0))
            if ref is None:
                ref = (o.x, U, rat)
                row.update(dx_max=0.0, dU_rel=0.0)
            else:
                nr = ~rat & ~ref[2]             # rattlers sit anywhere in their cages
                dx = (o.x - ref[0])[nr]
                dx -= dx.mean(0)
                row.update(dx_max=float(np.max(np.linalg.norm(dx, axis=1))),
                           dU_rel=float(abs(U - ref[1]) / max(abs(ref[1]), 1e-300)))
            rows.append(row)
            print(f"step {k} {v:14s} it {o.iterations:6d} ev {o.evaluations:6d} wall {wall:6.2f} s "
                  f"({row['ms_per_iteration']:.2f} ms/it; solve {solve_s:.2f} s, two-loop {loop_s:.2f} s) "
                  f"dx {row['dx_max']:.1e} dU {row['dU_rel']:.1e} plateau {row['plateau']} {o.reason}", flush=True)
        x = ref[0]                              # the chain follows the first variant
    return rows


def solves(cases=((1000, 1e-2), (1000, 10.0), (256, 1e-2)), repeats=200):
    """Factorisation and solve times (ms) of P at each cached quenched packing, per backend."""
    import scipy.sparse as sp

    out = {}
    for n, p0 in cases:
        z = np.load(make(n, p0, 0))
        m = ContactModel(z["diameters"], np.diag(z["box"]).astype(float), k_v=1e3, skin=0.1)
        P = pl.preconditioner(m, z["positions"].astype(float), 1e-3, 1e-3)
        b = np.random.default_rng(0).normal(size=P.shape[0])
        backends = {k: (lambda k=k: pl.factorize(P, k)) for k in pl.SOLVERS}
        try:
            import qdldl

            backends["qdldl"] = lambda: qdldl.Solver(sp.triu(P).tocsc())
        except ImportError:
            pass
        row = {}
        for k, make_f in backends.items():
            t = time.perf_counter()
            f = make_f()
            tf = time.perf_counter() - t
            f.solve(b)
            t = time.perf_counter()
            for _ in range(repeats):
                z_ = f.solve(b)
            ts = (time.perf_counter() - t) / repeats
            row[k] = dict(factor_ms=1e3 * tf, solve_ms=1e3 * ts,
                          residual=float(np.linalg.norm(P @ z_ - b) / np.linalg.norm(b)))
            print(f"N={n} P0={p0:g} {k:8s} factor {1e3 * tf:7.1f} ms  solve {1e3 * ts:6.3f} ms  "
                  f"residual {row[k]['residual']:.1e}", flush=True)
        out[f"N={n} P0={p0:g}"] = dict(dof=int(P.shape[0]), nnz=int(P.nnz), backends=row)
    return out


def summary(rows):
    out = {}
    for v in dict.fromkeys(r["variant"] for r in rows):
        rs = [r for r in rows if r["variant"] == v]
        base = [r for r in rows if r["variant"] == rows[0]["variant"]]
        out[v] = dict(steps=len(rs), iterations=float(np.mean([r["iterations"] for r in rs])),
                      evaluations=float(np.mean([r["evaluations"] for r in rs])),
                      wall=float(np.mean([r["wall"] for r in rs])),
                      ms_per_iteration=float(np.mean([r["ms_per_iteration"] for r in rs])),
                      solve_fraction=float(np.sum([r["solve_s"] for r in rs]) / np.sum([r["wall"] for r in rs])),
                      two_loop_fraction=float(np.sum([r["two_loop_s"] for r in rs]) / np.sum([r["wall"] for r in rs])),
                      wall_ratio_to_first=float(np.sum([r["wall"] for r in rs]) / np.sum([r["wall"] for r in base])),
                      dx_max=float(np.max([r["dx_max"] for r in rs])),
                      plateau_max=int(np.max([r.get("plateau", 0) for r in rs])),
                      all_converged=all(r["converged"] for r in rs))
    return out


def plot(path=OUT):
    """One panel per case with several variants (cost per iteration against iterations per
    step, labelled with the wall time relative to the case's first variant), and one panel of
    the plateaus (longest stretch without a 10x fall of the best mean force) against the
    iterations of each step, over every case that recorded them."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = json.loads(path.read_text())
    cases = sorted(k for k in data if k != "solves" and len(data[k]["summary"]) > 1)
    ncol = 3
    nrow = -(-(len(cases) + 1) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.2 * ncol, 4.0 * nrow), squeeze=False)
    for ax, case in zip(axes.flat, cases):
        for v, r in data[case]["summary"].items():
            ax.scatter(r["ms_per_iteration"], r["iterations"], s=40)
            ax.annotate(f"{v}: wall x{r['wall_ratio_to_first']:.2f}", (r["ms_per_iteration"], r["iterations"]),
                        fontsize=7)
        ax.set_xlabel("ms per L-BFGS iteration")
        ax.set_ylabel("iterations per AQS step (mean)")
        steps = next(iter(data[case]["summary"].values()))["steps"]
        ax.set_title(f"{case.split(' [')[0]}, {steps} steps ({data[case]['date']})", fontsize=8)
    ax = axes.flat[len(cases)]
    for case, c in sorted(data.items()):
        rows = [r for r in c.get("rows", []) if "plateau" in r] if case != "solves" else []
        if rows:
            ax.scatter([r["iterations"] for r in rows], [r["plateau"] for r in rows], s=14,
                       marker="o", label=case.split(" [")[0])
            bad = [r for r in rows if not r["converged"]]
            ax.scatter([r["iterations"] for r in bad], [r["plateau"] for r in bad], s=60, facecolors="none",
                       edgecolors="r")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("iterations of the step")
    ax.set_ylabel("longest plateau (iterations without a 10x fall)")
    ax.set_title("plateaus (red ring: not converged)", fontsize=9)
    ax.legend(fontsize=6)
    for ax in list(axes.flat)[len(cases) + 1:]:
        ax.set_visible(False)
    fig.tight_layout()
    fig.savefig(path.with_suffix(".png"), dpi=110)
    print(f"chart: {path.with_suffix('.png')}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="a chain of AQS steps, every variant from the same starts")
    r.add_argument("--n", type=int, default=1000)
    r.add_argument("--p0", type=float, default=1e-2)
    r.add_argument("--steps", type=int, default=6)
    r.add_argument("--step", type=float, default=1e-4)
    r.add_argument("--variants", nargs="*", choices=sorted(VARIANTS), default=None)
    r.add_argument("--seed", type=int, default=0)
    sub.add_parser("solves", help="factorisation and solve times of P alone, per backend")
    sub.add_parser("plot", help="the chart from the stored results")
    a = ap.parse_args(argv)
    if a.cmd == "run":
        if a.steps < 1 or not (0 < a.step < 0.1):
            ap.error("--steps must be >= 1 and --step in (0, 0.1)")
        rows = run(a.n, a.p0, a.steps, a.step, seed=a.seed, variants=a.variants)
        data = json.loads(OUT.read_text()) if OUT.exists() else {}
        case = f"N={a.n} P0={a.p0:g} step={a.step:g}" + (f" seed={a.seed}" if a.seed else "") + (f" [{', '.join(a.variants)}]" if a.variants else "")
        data[case] = dict(rows=rows, summary=summary(rows), date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                          note="machine shared with a 2-worker ensemble run: compare the ratios")
        OUT.parent.mkdir(parents=True, exist_ok=True)
        OUT.write_text(json.dumps(data, indent=1))
        for v, s in data[case]["summary"].items():
            print(f"{v:14s} it {s['iterations']:8.0f} wall {s['wall']:6.2f} s  {s['ms_per_iteration']:.2f} ms/it  "
                  f"solve {s['solve_fraction']:.0%} two-loop {s['two_loop_fraction']:.0%}  wall/first "
                  f"{s['wall_ratio_to_first']:.2f}  dx_max {s['dx_max']:.1e}")
    elif a.cmd == "solves":
        data = json.loads(OUT.read_text()) if OUT.exists() else {}
        data["solves"] = dict(results=solves(), date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                              note="machine shared with a 2-worker ensemble run: compare the ratios")
        OUT.write_text(json.dumps(data, indent=1))
    plot()


if __name__ == "__main__":
    main()
