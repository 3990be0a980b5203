"""Benchmark: LAMMPS' ABC-FIRE (``min_modify abcfire yes``: Echeverri Restrepo & Andric, Comput.
Mater. Sci. 218 (2023) 111978, the bias-corrected FIRE) against the paper's FIRE from the same
AQS starts (issue 14: "FIRE 2.0 options"). Cost (FIRE iterations, wall time per step, side by
side in one process) against "same minimum" (`bench_minimisers.compare`: non-rattler positions
to 1e-8, the same network, sigma on P's scale and P to 1e-8); the chain follows the paper's FIRE.

ABC-FIRE is run through a copy of the LAMMPS templates whose minimize.lmp adds ``abcfire yes``
to FIRE's min_modify (made in a temporary folder at start; the repository's templates are not
touched), with granshear's FIRE settings otherwise (eulerimplicit, delaystep 20, alpha0 0.25)
and tmax 2 (granshear's) or a larger tmax.

    python benchmarks/bench_abcfire.py --n 256 --p0 1e-2 --steps 12
writes benchmarks/results/bench_abcfire.json (one case per --n/--p0/--step) and bench_abcfire.png.
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_minimisers as B  # noqa: E402

from granshear.lammps_runtime import FireParams, LammpsSession, NotConvergedError, template_dir  # noqa: E402

OUT = Path(__file__).resolve().parent / "results" / "bench_abcfire.json"
FIRE_LINE = "min_modify integrator eulerimplicit tmax ${tmax} delaystep ${delaystep} alpha0 ${alpha0} dmax ${dmax}"


def abc_templates(where: Path) -> Path:
    """A copy of the templates with ``abcfire yes`` on FIRE's min_modify line."""
    for f in template_dir().glob("*.lmp"):
        shutil.copy(f, where / f.name)
    m = where / "minimize.lmp"
    txt = m.read_text()
    if FIRE_LINE not in txt:
        raise RuntimeError(f"minimize.lmp no longer has the line {FIRE_LINE!r}: update this benchmark")
    m.write_text(txt.replace(FIRE_LINE, FIRE_LINE + " abcfire yes"))
    return where


def run(args):
    tmp = tempfile.TemporaryDirectory()
    abc = abc_templates(Path(tmp.name))
    methods = {"fire": (None, FireParams())}
    for t in args.tmax:
        methods[f"abcfire tmax {t:g}"] = (abc, FireParams(tmax=float(t)))
    pk = B.load(args.n, args.p0, args.seed)
    rows = {k: [] for k in methods}
    with LammpsSession(pk) as s:
        default = s.templates
        s.minimize(FireParams())
        for step in range(1, args.steps + 1):
            B.affine_step(s, args.step)
            x_aff = s.positions()
            res = {}
            for name, (tdir, fp) in methods.items():
                s.templates = tdir or default
                s.set_positions(x_aff)
                t0 = time.perf_counter()
                try:
                    r = s.minimize(fp)
                except NotConvergedError as exc:   # recorded, never accepted as a minimum
                    r = exc.result
                res[name] = (s.packing(), s.observables(), r, time.perf_counter() - t0)
            s.templates = default
            pa, oa, _, _ = res["fire"]
            for name, (pb, ob, r, wall) in res.items():
                row = dict(step=step, iterations=int(r.iterations), wall=wall, converged=bool(r.converged),
                           pressure=float(ob["pressure"]), epa=float(ob["energy_per_particle"]))
                if name != "fire":
                    row.update(B.compare(pa, pb, oa, ob))
                rows[name].append(row)
            print(f"step {step:2d} P {oa['pressure']:.2e} | " + " | ".join(
                f"{k}: {rows[k][-1]['iterations']:7d} it {rows[k][-1]['wall']:6.2f} s"
                + ("" if k == "fire" else (" same" if rows[k][-1]["same_p"] else " DIFF"))
                + ("" if rows[k][-1]["converged"] else " NOT CONVERGED") for k in rows), flush=True)
            s.set_positions(pa.positions)   # the chain follows the paper's FIRE
    tmp.cleanup()
    fire = rows["fire"]
    summ = {}
    for name, rr in rows.items():
        it = np.array([r["iterations"] for r in rr], float)
        wall = np.array([r["wall"] for r in rr])
        summ[name] = dict(iterations_mean=float(it.mean()), iterations_median=float(np.median(it)),
                          wall_total=float(wall.sum()), converged=int(sum(r["converged"] for r in rr)), steps=len(rr),
                          fire_over_this_iterations=float(np.mean([r["iterations"] for r in fire]) / it.mean()),
                          fire_over_this_wall=float(sum(r["wall"] for r in fire) / wall.sum()))
        if name != "fire":
            summ[name]["same_minimum"] = int(sum(r["same_p"] for r in rr))
    for k, v in summ.items():
        print(k, json.dumps(v))
    key = f"aqs_n{args.n}_p0{args.p0:g}_step{args.step:g}"
    data = json.loads(OUT.read_text()) if OUT.exists() else {}
    data[key] = dict(n=args.n, p0=args.p0, step=args.step, steps=args.steps, seed=args.seed, summary=summ, rows=rows)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(data, indent=1))
    plot(data)


def plot(data):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(data), figsize=(5 * len(data), 3.8), squeeze=False)
    for ax, (key, c) in zip(axes[0], sorted(data.items())):
        for name, rr in c["rows"].items():
            sm = c["summary"][name]
            lab = f"{name}: {sm['iterations_mean']:.3g} it/step" + (
                "" if name == "fire" else f", same min. {sm['same_minimum']}/{sm['steps']}")
            ax.semilogy([r["step"] for r in rr], [r["iterations"] for r in rr], "o-", ms=3, label=lab)
        ax.set(xlabel="AQS step", ylabel="FIRE iterations", title=f"N = {c['n']}, P0 = {c['p0']:g}, δε = {c['step']:g}")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(OUT.with_suffix(".png"), dpi=110)
    plt.close(fig)
    print(f"wrote {OUT} and {OUT.with_suffix('.png')}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=256)
    ap.add_argument("--p0", type=float, default=1e-2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=12)
    ap.add_argument("--step", type=float, default=1e-4)
    ap.add_argument("--tmax", type=float, nargs="+", default=[2.0, 5.0], help="ABC-FIRE's tmax values")
    run(ap.parse_args(argv))
    return 0


if __name__ == "__main__":
    sys.exit(main())
