"""Checkpointed quench: a quench killed (SIGKILL) at any moment — in the jamming search, in the
compression to P0, in the refinement, inside a store transaction, before its first checkpoint —
and called again with ``resume=True`` is bit for bit the uninterrupted quench.

How (granshear.quench): every ``checkpoint_every``-th minimisation stores the log, the packing
and the protocol's state, and the quench itself reopens LAMMPS from that packing, as a resume
does. The case (N = 24, 2D, dphi0 = 1e-3) makes 48 minimisations: jamming search 0-39,
compression 40-43, refinement 44-47; with checkpoint_every = 3 the last checkpoints before
the kills below are in each of those stages.
"""
import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from granshear import quench as gq
from granshear.packing import random_packing
from granshear.store import Store

KW = dict(dphi0=1e-3, dphi_min=1e-5, checkpoint_every=3)

_CHILD = r"""
import sys
mode, k, path = sys.argv[1], int(sys.argv[2]), sys.argv[3]
import granshear.quench as gq
from granshear.packing import random_packing
from granshear.store import Store
from granshear.testing import kill_after_call, kill_in_transaction

if mode == "min":            # killed right after minimisation k (before anything else is done)
    kill_after_call(gq, "relax_min", k)
else:                        # killed inside the k-th store transaction, before its rename
    kill_in_transaction(k)
gq.quench(random_packing(24, 2, 0.80, seed=4), 1e-2, dphi0=1e-3, dphi_min=1e-5, checkpoint_every=3,
          store=Store(path))
"""


def _start():
    return random_packing(24, 2, 0.80, seed=4)


@pytest.fixture(scope="module")
def reference():
    return gq.quench(_start(), 1e-2, **KW)


def _same(a, b):
    assert a.phi_j == b.phi_j and a.pressure == b.pressure and a.n_minimizations == b.n_minimizations
    assert a.iterations == b.iterations and a.message == b.message
    np.testing.assert_array_equal(a.packing.positions, b.packing.positions)
    np.testing.assert_array_equal(a.packing.box, b.packing.box)
    np.testing.assert_array_equal(a.packing_jammed.positions, b.packing_jammed.positions)
    for col in gq.LOG_KEYS:
        np.testing.assert_array_equal(a.log[col], b.log[col], err_msg=col)


def test_the_case_crosses_every_stage(reference):
    ph = list(reference.log["phase"])
    assert ph.count("jam") == 40 and ph.count("compress") == 4 and ph.count("refine") == 4
    assert abs(reference.pressure - 1e-2) <= 0.02 * 1e-2


# (mode, k): after minimisation 20 (last checkpoint at 18: jamming search), 43 (at 42:
# compression, the jammed state and the state below P0 stored with it), 47 (at 45: refinement,
# its bracketing and best states), 2 (before the first checkpoint: made again from the start),
# and inside the 6th store transaction (a checkpoint half written)
CASES = [("min", 20), ("min", 43), ("min", 47), ("min", 2), ("flush", 6)]


@pytest.mark.parametrize("mode,k", CASES, ids=[f"{m}{k}" for m, k in CASES])
def test_killed_quench_resumes_bit_for_bit(tmp_path, reference, mode, k):
    path = tmp_path / "q.h5"
    child = subprocess.run([sys.executable, "-c", _CHILD, mode, str(k), str(path)], capture_output=True, text=True,
                           timeout=300)
    assert child.returncode == -signal.SIGKILL, child.stderr[-2000:]
    st = Store(path)
    assert st.has_run("quench") and not st.run_attrs("quench")["complete"]
    before = len(st.read_log("quench").get("phase", []))
    # (stored: the rows up to the last whole checkpoint; transactions 1-2 create the run and store its start)
    assert before == (3 * (k // 3) if mode == "min" else 3 * (k - 3))
    res = gq.quench(_start(), 1e-2, store=st, resume=True, **KW)
    _same(res, reference)
    a = st.run_attrs("quench")
    assert a["complete"] and a["result"]["n_minimizations"] == 48 and a["params"]["checkpoint_every"] == 3
    stored = st.read_log("quench")
    np.testing.assert_array_equal(stored["pressure"], reference.log["pressure"])
    np.testing.assert_array_equal(st.read_run_packing("quench", "p0").positions, reference.packing.positions)
    assert res.wall_time > 0


def test_checkpoint_interval_is_part_of_the_identity(tmp_path, reference):
    """Reopening LAMMPS changes the round-off the jamming search amplifies: the interval is recorded
    (only when set), a store holds one interval's quench, and a resume with another is refused."""
    plain = gq.quench(_start(), 1e-2, dphi0=1e-3, dphi_min=1e-5)
    assert "checkpoint_every" not in plain.params and reference.params["checkpoint_every"] == 3
    st = Store(tmp_path / "q.h5")
    gq.quench(_start(), 1e-2, store=st, **KW)
    with pytest.raises(ValueError, match="complete quench: nothing to resume"):
        gq.quench(_start(), 1e-2, store=st, resume=True, **KW)
    with pytest.raises(FileExistsError, match="run 'quench' exists"):
        gq.quench(_start(), 1e-2, store=st, **KW)
    st2 = Store(tmp_path / "q2.h5")
    child = subprocess.run([sys.executable, "-c", _CHILD, "min", "20", str(st2.path)], capture_output=True,
                           text=True, timeout=300)
    assert child.returncode == -signal.SIGKILL, child.stderr[-2000:]
    with pytest.raises(ValueError, match=r"differ: \['checkpoint_every'\]"):
        gq.quench(_start(), 1e-2, store=st2, resume=True, **dict(KW, checkpoint_every=4))
    with pytest.raises(ValueError, match=r"another packing.*\['start'\]"):
        gq.quench(random_packing(24, 2, 0.80, seed=5), 1e-2, store=st2, resume=True, **KW)
    assert not st2.run_attrs("quench")["complete"]  # (refusals write nothing)
    _same(gq.quench(_start(), 1e-2, store=st2, resume=True, **KW), reference)


def test_stored_quench_without_checkpoints_is_what_store_quench_writes(tmp_path):
    """``store=`` without an interval stores what quench + store_quench store (one LAMMPS instance
    throughout: the same numbers bit for bit, no checkpoint packings)."""
    kw = dict(dphi0=1e-3, dphi_min=1e-5)
    a, b = Store(tmp_path / "a.h5"), Store(tmp_path / "b.h5")
    res = gq.quench(_start(), 1e-2, **kw)
    gq.store_quench(a, "quench", _start(), res)
    gq.quench(_start(), 1e-2, store=b, **kw)
    assert sorted(a.run_packings("quench")) == sorted(b.run_packings("quench")) == ["jammed", "p0", "start"]
    ra, rb = a.run_attrs("quench"), b.run_attrs("quench")
    assert ra["params"] == rb["params"] and rb["complete"]
    assert {k: v for k, v in ra["result"].items() if k != "wall_time"} == \
        {k: v for k, v in rb["result"].items() if k != "wall_time"}
    la, lb = a.read_log("quench"), b.read_log("quench")
    for col in gq.LOG_KEYS:
        np.testing.assert_array_equal(la[col], lb[col], err_msg=col)
    assert rb["provenance"]["wall_time"] > 0


@pytest.mark.parametrize("bad", [0, -3, 2.5, True, "5"])
def test_bad_checkpoint_interval(bad):
    with pytest.raises(ValueError, match="checkpoint_every .minimisations between checkpoints. must be None or an "
                                         "integer >= 1"):
        gq.quench(_start(), 1e-2, checkpoint_every=bad)


def test_a_store_whose_log_and_checkpoint_disagree_is_refused(tmp_path):
    """A checkpoint says how many minimisations came before it; a log that holds another number
    (a store edited or broken by hand) is refused with a RuntimeError naming both, not spliced."""
    import h5py

    path = tmp_path / "q.h5"
    child = subprocess.run([sys.executable, "-c", _CHILD, "min", "20", str(path)], capture_output=True, text=True,
                           timeout=300)
    assert child.returncode == -signal.SIGKILL, child.stderr[-2000:]
    with h5py.File(path, "a") as f:
        g = f["runs/quench"]
        for ds in g["log"].values():
            ds.resize(15, axis=0)
        g.attrs["last_complete_step"] = 14
    with pytest.raises(RuntimeError, match="its log holds 15 minimisations, its checkpoint 18"):
        gq.quench(_start(), 1e-2, store=Store(path), resume=True, **KW)
