"""Exact resume (issue 16): a run killed (SIGKILL) at any moment — between steps, after a rows-only
flush, inside a store transaction — and called again is bit for bit the uninterrupted run,
through plastic events: AQS, cyclic shear, decompression, and the quickstart workflow.

How (granshear.shear.checkpoints): every flush_every-th step is a checkpoint, and the run
itself reopens its LAMMPS instance from the checkpoint packing, so a resume sees exactly the
inputs the uninterrupted run saw. The fixture packing (tests/data, N = 48, 2D, P ~ 7) has a
stress drop within eps = 0.03 in steps of 1e-3.
"""
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from granshear import shear
from granshear.packing import Packing
from granshear.store import Store

DATA = Path(__file__).parent / "data"
ROOT = Path(__file__).resolve().parents[1]

_CHILD = r"""
import os, signal, sys
mode, k, path, which = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4]
import granshear.shear.runner as runner, granshear.shear.decompress as dec
from granshear import shear
from granshear.store import Store

def die():
    os.kill(os.getpid(), signal.SIGKILL)

if mode == "step":            # killed right after step k was computed (before it is recorded)
    orig = runner.shear_step
    def shear_step(session, a, b, params, index, *args, **kw):
        st = orig(session, a, b, params, index, *args, **kw)
        if index == k:
            die()
        return st
    runner.shear_step = shear_step
    orig_relax = dec.relax
    count = [0]
    def relax(*a, **kw):
        count[0] += 1
        if count[0] == k:
            die()
        return orig_relax(*a, **kw)
    dec.relax = relax
elif mode == "flush":          # killed inside the k-th store transaction, before its rename
    from granshear.testing import kill_in_transaction
    kill_in_transaction(k)
st = Store(path)
p = st.read_packing("start")
kw = dict(flush_every=7, flush_seconds=float(sys.argv[5]), store=st, run="r")
if os.environ.get("GS_MINIMIZER"):
    kw["minimizer"] = os.environ["GS_MINIMIZER"]
if which == "aqs":
    shear.aqs(p, 0.03, 1e-3, **kw)
elif which == "cycle":
    shear.cycle(p, 4e-3, 1e-3, symmetric=True, cycles=2, **kw)
else:
    shear.decompress_to_jamming(st.read_packing("sheared"), schedule=lambda P: -1e-3 if P > 0.5 else -1e-4, **kw)
"""


def _SCHED(P):  # coarse decompression steps (23 steps to unjamming), as in the child
    return -1e-3 if P > 0.5 else -1e-4


@pytest.fixture(scope="module")
def start():
    z = np.load(DATA / "shear_reference.npz")
    p = Packing(positions=z["positions"], diameters=z["diameters"], box=z["box"], tilt=z["tilt"], d=2)
    sheared = shear.aqs(p, 0.03, 1e-3).packing
    return p, sheared


def _uninterrupted(which, p, sheared):
    if which == "aqs":
        return shear.aqs(p, 0.03, 1e-3, flush_every=7).log
    if which == "cycle":
        return shear.cycle(p, 4e-3, 1e-3, symmetric=True, cycles=2, flush_every=7).log
    return shear.decompress_to_jamming(sheared, schedule=_SCHED, flush_every=7).log


def _run_killed(tmp_path, start, which, mode, k, seconds, minimizer=None):
    p, sheared = start
    path = tmp_path / f"{which}.h5"
    st = Store(path)
    st.write_packing("start", p)
    st.write_packing("sheared", sheared)
    env = dict(os.environ, **({"GS_MINIMIZER": minimizer} if minimizer else {}))
    child = subprocess.run([sys.executable, "-c", _CHILD, mode, str(k), str(path), which, str(seconds)],
                           capture_output=True, text=True, timeout=300, env=env)
    assert child.returncode == -signal.SIGKILL, child.stderr[-2000:]
    a = st.run_attrs("r") if st.has_run("r") else None
    assert a is None or not a["complete"]
    return st


# (which, mode, k, flush_seconds): kills between checkpoints with rows flushed after every step
# (rows beyond the checkpoint must be recomputed identically), right after a checkpoint, inside
# a transaction (the 3rd / 9th store commit), and before the first checkpoint
CASES = [("aqs", "step", 17, 1e-9), ("aqs", "step", 15, 1e9), ("aqs", "flush", 9, 1e-9), ("aqs", "step", 3, 1e9),
         ("cycle", "step", 23, 1e-9), ("cycle", "flush", 6, 1e9),
         ("decompress", "step", 18, 1e-9), ("decompress", "flush", 4, 1e9)]


@pytest.mark.parametrize("which,mode,k,seconds", CASES, ids=[f"{c[0]}-{c[1]}{c[2]}" for c in CASES])
def test_killed_run_resumes_bit_for_bit(tmp_path, start, which, mode, k, seconds):
    p, sheared = start
    ref = _uninterrupted(which, p, sheared)
    st = _run_killed(tmp_path, start, which, mode, k, seconds)
    if which == "decompress":
        res = shear.decompress_to_jamming(sheared, schedule=_SCHED, flush_every=7, flush_seconds=seconds, store=st,
                                          run="r")
        log = res.log
    elif which == "aqs":
        log = shear.aqs(p, 0.03, 1e-3, flush_every=7, flush_seconds=seconds, store=st, run="r").log
    else:
        log = shear.cycle(p, 4e-3, 1e-3, symmetric=True, cycles=2, flush_every=7, flush_seconds=seconds,
                          store=st, run="r").log
    stored = st.read_log("r")
    assert st.run_attrs("r")["complete"]
    for col in ref:
        if col == "wall_time":
            continue
        np.testing.assert_array_equal(log[col], ref[col], err_msg=col)
        np.testing.assert_array_equal(stored[col], ref[col], err_msg=col)
    if which == "aqs":
        assert np.sum(np.diff(ref["stress"]) < 0) >= 1      # the compared curve crosses a plastic event


def test_killed_plbfgs_run_resumes_bit_for_bit(tmp_path, start):
    """minimizer="plbfgs" keeps its preconditioner between the steps of one LAMMPS instance; the
    instance restarts at every checkpoint in the uninterrupted run too, so a resume is exact."""
    p, _ = start
    ref = shear.aqs(p, 0.03, 1e-3, flush_every=7, minimizer="plbfgs").log
    st = _run_killed(tmp_path, start, "aqs", "step", 17, 1e-9, minimizer="plbfgs")
    log = shear.aqs(p, 0.03, 1e-3, flush_every=7, flush_seconds=1e-9, store=st, run="r", minimizer="plbfgs").log
    assert st.run_attrs("r")["complete"] and "plbfgs_memory" in st.run_attrs("r")["params"]["minimizer"]
    for col in ref:
        if col != "wall_time":
            np.testing.assert_array_equal(log[col], ref[col], err_msg=col)
    assert np.sum(np.diff(ref["stress"]) < 0) >= 1


def test_a_resume_that_is_not_the_same_run_is_refused(tmp_path, start):
    """If the stored rows after the checkpoint disagree with the recomputed ones (here: tampered
    with), the resume stops with ResumeMismatchError instead of splicing two runs."""
    from granshear.shear.checkpoints import ResumeMismatchError

    p, _ = start
    st = _run_killed(tmp_path, start, "aqs", "step", 17, 1e-9)
    import h5py

    with h5py.File(st.path, "a") as f:     # tamper with a row after the checkpoint at step 14
        f["runs/r/log/stress"][16] += 1e-3
    with pytest.raises(ResumeMismatchError, match="step 16.*stress"):
        shear.aqs(p, 0.03, 1e-3, flush_every=7, flush_seconds=1e-9, store=st, run="r")


@pytest.mark.slow
def test_quickstart_killed_and_rerun_is_the_same_curve(tmp_path):
    """The issue's reproduction, smaller: the quickstart (N = 48 here) killed after its step-50
    checkpoint (at step 53 of 55) and rerun with the same --out gives the uninterrupted curve bit for
    bit."""
    args = ["--preset", "one", "--set", "n=48", "--set", "sweeps=300", "--set", "max_strain=0.055", "--set", "step=1e-3",
            "--set", "dphi0=1e-3", "--set", "dphi_min=1e-5"]  # a coarser jamming search: the resume is the point
    script = ROOT / "workflows" / "quickstart.py"
    env = dict(os.environ, MPLBACKEND="Agg")
    a = subprocess.run([sys.executable, str(script), *args, "--out", str(tmp_path / "A")], capture_output=True,
                       text=True, timeout=600, env=env)
    assert a.returncode == 0, a.stderr[-2000:]
    killer = ("import runpy, sys, os, signal; import granshear.shear.runner as r; o = r.shear_step\n"
              "def s(*a, **k):\n    st = o(*a, **k)\n    if st.index == 53: os.kill(os.getpid(), signal.SIGKILL)\n"
              "    return st\nr.shear_step = s\nsys.argv = sys.argv[1:]\n"
              "runpy.run_path(sys.argv[0], run_name='__main__')\n")
    b = subprocess.run([sys.executable, "-c", killer, str(script), *args, "--out", str(tmp_path / "B")],
                       capture_output=True, text=True, timeout=600, env=env)
    assert b.returncode == -signal.SIGKILL, b.stderr[-2000:]
    b2 = subprocess.run([sys.executable, str(script), *args, "--out", str(tmp_path / "B")], capture_output=True,
                        text=True, timeout=600, env=env)
    assert b2.returncode == 0, b2.stderr[-2000:]
    la, lb = (_aqs_log(tmp_path / x) for x in ("A", "B"))
    assert len(la["strain"]) == 56
    for col in ("strain", "stress", "pressure", "energy", "iterations", "z"):
        np.testing.assert_array_equal(la[col], lb[col], err_msg=col)


def _aqs_log(out: Path) -> dict:
    st = Store(next(out.glob("*.h5")), create=False)
    runs = [r for r in st.runs() if st.run_attrs(r).get("kind") == "aqs"]
    assert len(runs) == 1
    return st.read_log(runs[0])


def test_compacted_checkpoint_resumes_bit_for_bit(tmp_path, start):
    """A killed AQS run archived by `granshear.archive.compact_store` (what a session commits
    under docs/data/) resumes from the compact copy, on another path, to the uninterrupted run
    bit for bit; the unfinished run keeps its checkpoint."""
    from granshear.archive import compact_store

    p, sheared = start
    ref = _uninterrupted("aqs", p, sheared)
    st = _run_killed(tmp_path, start, "aqs", "step", 17, 1e-9)
    info = compact_store(st.path, tmp_path / "copy" / "aqs.h5")
    assert not info["finished"] and not any(d.startswith("r/") for d in info["dropped"])
    cp = Store(tmp_path / "copy" / "aqs.h5", create=False)
    res = shear.aqs(cp.read_packing("start"), 0.03, 1e-3, flush_every=7, flush_seconds=1e-9, store=cp, run="r")
    assert res.resumed_from >= 14  # (from the copy's checkpoint, not from the start)
    for k in ("strain", "stress", "pressure", "energy"):
        np.testing.assert_array_equal(res.log[k], ref[k])


def test_a_run_out_of_iteration_budget_resumes_with_a_larger_one_bit_for_bit(tmp_path, start):
    """FIRE's iteration budget (maxiter, restarts: `granshear.minimizers.BUDGET_FIELDS`) is not
    physics: a run whose step used its budget up fails loudly, keeps every step before it, and
    resumed with a larger budget is bit for bit the run made with that budget from the start; the
    change is recorded on the run. Any other minimiser change is still refused."""
    from granshear.lammps_runtime import NotConvergedError

    p, _ = start
    ref = shear.aqs(p, 0.03, 1e-3, flush_every=7).log
    it = np.asarray(ref["iterations"])
    # the first step after the first checkpoint that needs more iterations than every step before it
    m = next((k for k in range(8, len(it)) if it[k] > it[1:k].max() + 1), None)
    assert m is not None, f"the fixture's AQS iterations per step {it.tolist()} have no step to run out of budget"
    budget = int(it[1:m].max()) + 1
    st = Store(tmp_path / "b.h5")
    with pytest.raises(NotConvergedError, match=f"maxiter = {budget} was used up"):
        shear.aqs(p, 0.03, 1e-3, flush_every=7, flush_seconds=1e-9, store=st, run="r", maxiter=budget)
    a = st.run_attrs("r")
    assert not a["complete"] and 7 <= a["last_complete_step"] == m - 1  # every converged step was kept
    assert a["params"]["minimizer"]["maxiter"] == budget and "budget_changes" not in a
    # another minimiser setting beside the budget: still another run, refused naming it
    with pytest.raises(ValueError, match=r"differ: \['minimizer \(maxiter: .*tmax: stored 2.0, requested 1.5\)"):
        shear.aqs(p, 0.03, 1e-3, flush_every=7, store=st, run="r", tmax=1.5)
    res = shear.aqs(p, 0.03, 1e-3, flush_every=7, flush_seconds=1e-9, store=st, run="r")  # the default budget
    for col in ("strain", "stress", "pressure", "energy", "iterations", "z", "mean_force"):
        np.testing.assert_array_equal(res.log[col], ref[col], err_msg=col)
    a = st.run_attrs("r")
    assert a["complete"] and a["params"]["minimizer"]["maxiter"] == budget  # the run's own record is kept
    assert [(c["from_step"], c["budget"]) for c in a["budget_changes"]] == [(m, dict(maxiter=1_000_000, restarts=2))]


def test_only_plain_fire_has_a_budget():
    """Only plain FIRE's maxiter/restarts are a budget; for the hybrids maxiter switches methods."""
    from dataclasses import asdict

    from granshear.lammps_runtime import FireParams
    from granshear.minimizers import resolve_minimizer, same_but_budget

    f = asdict(FireParams())
    assert same_but_budget(f, dict(f, maxiter=10)) and same_but_budget(f, dict(f, restarts=0)) and same_but_budget(f, f)
    assert not same_but_budget(f, dict(f, maxiter=10, tol=1e-12))
    assert not same_but_budget(f, dict(f, min_style="cg", maxiter=10))
    pl = asdict(resolve_minimizer("plbfgs"))
    assert not same_but_budget(pl, dict(pl, maxiter=10))
