"""Benchmark: the paper's FIRE in one run against FIRE restarted every ``chunk`` iterations, on one
stored AQS step that is expensive (an unjamming step near jamming). Cost: FIRE iterations
and wall time, side by side in one process; error: the end state against the continuous run's
(mean force, E/N, P, sigma, RMS displacement of the particles).

Why: the central run's P0 = 1e-2, phi_g = 0.64, seed-3 sample has a step (eps 0.002 -> 0.0025)
whose continuous FIRE did not reach the paper's mean force of 1e-11 within 10^6 iterations
(`NotConvergedError`); with 10^7 it needed 1 000 387. Unjammed steps are 0-10 % of a near-jamming
curve's steps and 27-38 % of its cost (pipeline's cost NOTE). A restart throws the inertia
away; in a state that is unjamming (E/N -> 0) that inertia may only make FIRE oscillate.

Why several start states: the iteration count of such a step moves by ~10 % with round-off.
The run itself (one LAMMPS instance through the steps before) needed 1 000 387 iterations. The
same start state in a fresh LAMMPS instance, which sums forces in another order, needed 892 147.
So ``--repeats`` runs every method from several start states: the first as rebuilt, the
others displaced by ``--jitter`` (1e-12).

How: the step's start state is rebuilt from the run's last checkpoint before it by replaying the
run's own steps (`granshear.shear.aqs`, same step and minimiser), and the replay is checked
against the stored iterations of every replayed step (bit for bit, else it stops). Restarted
FIRE is *not* the paper's protocol, and it changes the trajectory of every step that needs more
than ``chunk`` iterations; this measures whether it would pay, not a setting to use.

    python benchmarks/bench_fire_restarts.py --store runs/fig3_central/samples/P0.01_phig0.64_s3.h5 --step 5
writes benchmarks/results/bench_fire_restarts.json (one case per store and step) and
bench_fire_restarts.png, and keeps the rebuilt start state in bench_fire_restarts_starts.h5: a
rerun reads it from there, since the run's checkpoint moves on (every 50 steps).
"""
from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from granshear import shear
from granshear.lammps_runtime import FireParams, LammpsSession
from granshear.minimizers import resolve_minimizer
from granshear.provenance import provenance
from granshear.shear.checkpoints import session_packing
from granshear.shear.step import apply_strain
from granshear.store import Store

OUT = Path(__file__).resolve().parent / "results" / "bench_fire_restarts.json"
#: the rebuilt start states (a run's checkpoint moves on, so a later rerun reads them from here)
STARTS = OUT.with_name("bench_fire_restarts_starts.h5")


def start_state(store: Path, step: int):
    """(packing before AQS step ``step``, its strain, the step's target strain, the run's FireParams)
    replayed from the run's checkpoint; the replayed iterations must equal the stored ones."""
    st = Store(store, create=False)
    a, log = st.run_attrs("shear"), st.read_log("shear")
    ck = st.read_run_packing("shear", "checkpoint")
    k0 = int(ck.info.get("checkpoint_step", 0))
    if not k0 < step <= int(a["last_complete_step"]) + 1:
        raise SystemExit(f"error: --step {step} must lie after the checkpoint (step {k0}) and at most one past the "
                         f"last stored step ({a['last_complete_step']})")
    fire = resolve_minimizer(a["params"]["minimizer"])
    fire = FireParams(**{**asdict(fire), "maxiter": 10_000_000})  # (a budget only: granshear.minimizers)
    strain = np.asarray(log["strain"], float)
    pk, eps0 = ck, float(strain[k0])
    if step - 1 > k0:
        r = shear.aqs(ck, float(strain[step - 1]), float(a["params"]["step"]), minimizer=fire,
                      flush_every=int(a["params"].get("checkpoint_every", 50)))
        want = np.asarray(log["iterations"][k0 + 1:step])
        got = np.asarray(r.log["iterations"][1:])
        if not np.array_equal(want, got):
            raise SystemExit(f"error: the replay is not the stored run (iterations {got.tolist()} against "
                             f"{want.tolist()})")
        pk, eps0 = r.packing, float(strain[step - 1])
    target = eps0 + float(a["params"]["step"])
    return pk, eps0, target, fire


def relax_chunked(pk, eps0, target, fire: FireParams, chunk, jitter=0.0, seed=0):
    """Apply the step and minimise with FIRE restarted every ``chunk`` iterations (None: one run);
    returns the trace [(iterations, mean force, E/N)], the final packing and the wall time.
    ``jitter`` > 0 displaces every particle by a random vector of that size first (a stand-in
    for the round-off by which two LAMMPS instances differ)."""
    start = session_packing(pk)
    if jitter > 0:
        rng = np.random.default_rng(seed)
        start = start.copy(positions=start.positions + jitter * rng.standard_normal(start.positions.shape))
    s = LammpsSession(start, k_v=1e3)
    try:
        apply_strain(s, eps0, target)
        t0, it, trace = time.perf_counter(), 0, []
        p = FireParams(**{**asdict(fire), "maxiter": chunk or fire.maxiter, "restarts": 0})
        while it < fire.maxiter:
            res = s.minimize(p, raise_on_failure=False)
            it += res.iterations
            trace.append((it, res.mean_force, res.energy_per_particle))
            if res.converged or chunk is None:
                break
        wall = time.perf_counter() - t0
        obs = s.observables()
        out = s.packing(strain=target)
        return dict(trace=trace, converged=bool(res.converged), iterations=it, wall=wall,
                    mean_force=res.mean_force, energy_per_particle=res.energy_per_particle,
                    pressure=obs["pressure"], stress=obs["shear_stress"]), out
    finally:
        s.close()


def rms_displacement(a, b) -> float:
    """RMS displacement of all particles between two states of one box (minimum image, tilt
    included): in an unjammed end state every particle is a rattler, so none is left out."""
    d = a.minimum_image(b.positions - a.positions)
    return float(np.sqrt((d ** 2).sum(axis=1).mean()))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--store", required=True, help="a sample store with a 'shear' run and a checkpoint")
    ap.add_argument("--step", type=int, required=True, help="the AQS step to study (index in the run's log)")
    ap.add_argument("--chunks", type=int, nargs="+", default=[20_000, 100_000],
                    help="restart intervals in FIRE iterations (default 20000 100000)")
    ap.add_argument("--repeats", type=int, default=1,
                    help="start states per method: the first as rebuilt, the others displaced by --jitter "
                         "(default 1)")
    ap.add_argument("--jitter", type=float, default=1e-12,
                    help="random displacement of the repeated start states (default 1e-12, round-off size)")
    ap.add_argument("--out", default=str(OUT))
    args = ap.parse_args(argv)
    if any(c < 1 for c in args.chunks):
        raise SystemExit(f"error: --chunks must be integers >= 1, got {args.chunks}")
    t0 = time.perf_counter()
    label = f"{Path(args.store).stem}_step{args.step}"
    starts = Store(STARTS)
    if label in starts.packings():  # (rebuilt and checked before; the run's checkpoint may have moved on)
        pk = starts.read_packing(label)
        eps0, target, fire = pk.info["eps0"], pk.info["target"], FireParams(**pk.info["fire"])
    else:
        pk, eps0, target, fire = start_state(Path(args.store), args.step)
        starts.write_packing(label, pk.copy(info=dict(pk.info, eps0=eps0, target=target, fire=asdict(fire))))
    print(f"start state of step {args.step} (eps {eps0:g} -> {target:g}) rebuilt in {time.perf_counter() - t0:.0f} s",
          flush=True)
    if args.repeats < 1 or not args.jitter > 0:
        raise SystemExit(f"error: --repeats must be >= 1 and --jitter > 0, got {args.repeats}, {args.jitter}")
    stored = int(Store(Path(args.store), create=False).read_log("shear")["iterations"][args.step])
    rows, ref_pk = [], None
    for rep in range(args.repeats):
        jit = 0.0 if rep == 0 else args.jitter
        for c in [None] + list(args.chunks):
            r, r_pk = relax_chunked(pk, eps0, target, fire, c, jitter=jit, seed=rep)
            if c is None and rep == 0:
                ref_pk = r_pk
            r["rms_to_continuous"] = rms_displacement(ref_pk, r_pk)
            rows.append(dict(chunk=c, repeat=rep, jitter=jit, **r))
            print(f"{'continuous' if c is None else f'restart every {c}'} (start {rep}): {r['iterations']} iterations, "
                  f"{r['wall']:.0f} s, converged {r['converged']}, E/N {r['energy_per_particle']:.2e}, "
                  f"RMS to the first continuous {r['rms_to_continuous']:.2e}", flush=True)
    case = dict(store=str(args.store), step=args.step, eps=[eps0, target], n=pk.n, rows=rows,
                stored_iterations=stored,  # (the run itself: one LAMMPS instance through the steps before)
                provenance=provenance(params=dict(store=str(args.store), step=args.step, chunks=args.chunks)))
    out = Path(args.out)
    data = json.loads(out.read_text()) if out.is_file() else {"cases": []}
    data["cases"] = [c for c in data["cases"] if (c["store"], c["step"]) != (case["store"], case["step"])] + [case]
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(data, indent=1))
    plot(data, out.with_suffix(".png"))
    print(f"wrote {out} and {out.with_suffix('.png')}")


def plot(data, png):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(data["cases"]), figsize=(5.5 * len(data["cases"]), 4), squeeze=False)
    for ax, case in zip(axes[0], data["cases"]):
        for i, r in enumerate(case["rows"]):
            tr = np.asarray(r["trace"], float)
            lab = "continuous (paper)" if r["chunk"] is None else f"restart every {r['chunk']:g}"
            ax.semilogy(tr[:, 0], tr[:, 1], "o-" if r["chunk"] else "s", ms=4, color=f"C{i % 10}",
                        label=f"{lab}, start {r.get('repeat', 0)}: {r['iterations']:.3g} it")
        if case.get("stored_iterations"):
            ax.axvline(case["stored_iterations"], color="grey", lw=0.8, ls="--",
                       label=f"the run itself: {case['stored_iterations']:.3g} it")
        ax.axhline(1e-11, color="k", lw=0.8, ls=":", label="tol 1e-11")
        ax.set(xlabel="FIRE iterations", ylabel="mean residual force",
               title=f"{Path(case['store']).stem}, step {case['step']} (N = {case['n']})")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
