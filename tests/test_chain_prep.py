"""Chain preparations in the pipeline (`chain_spacing`, `chain_prev`): the next state of one
swap-MC chain as a preparation -- a fixed run of chain_spacing x tau_alpha sweeps from the
preparation before, accepted only where F_s(k_peak) between the two fell below 1/e -- its
identity, its reuse by samples, and the refusals. N = 64 fluid states at phi = 0.50 (tau_alpha
~ 400 sweeps; seconds)."""
import math

import numpy as np
import pytest

from granshear.pipeline import CHAIN_RUN, prepare_task, sample_task
from granshear.store import Store
from granshear.swapmc.chain import packing_digest

T = dict(n=64, d=3, sweeps=2000, swap_window=0.2, min_tau=3.0, max_sweeps=200_000, phi_g=0.50)


@pytest.fixture(scope="module")
def first(tmp_path_factory):
    """The chain's first preparation: an independent chain judged by its rule (seed 0)."""
    path = tmp_path_factory.mktemp("chain") / "prep_s0.h5"
    prepare_task(dict(T, seed=0), path)
    return path


def _final(path):
    st = Store(path, create=False)
    a = st.run_attrs("swapmc")
    return st.read_packing(a["result"]["chunks"][-1]) if a["kind"] == "swapmc_chain" else st.read_packing("swapmc")


def test_a_chain_preparation_continues_the_one_before(first, tmp_path):
    tau = Store(first, create=False).run_attrs("swapmc")["result"]["tau_alpha"]
    one, two = tmp_path / "prep_s1.h5", tmp_path / "prep_s2.h5"
    s1 = prepare_task(dict(T, seed=1, chain_spacing=3.0, chain_prev=str(first)), one)
    s2 = prepare_task(dict(T, seed=2, chain_spacing=3.0, chain_prev=str(one)), two)
    for path, prev, s in ((one, first, s1), (two, one, s2)):
        st = Store(path, create=False)
        lk = st.run_attrs(CHAIN_RUN)
        assert lk["complete"] and lk["result"]["independent"] and lk["result"]["fs_between"] < math.exp(-1)
        # the start is the state before, the spacing 3 tau_alpha of the chain's first preparation
        assert lk["params"]["start"] == packing_digest(_final(prev))
        assert lk["params"]["tau_alpha"] == tau and lk["params"]["first_seed"] == 0
        assert lk["params"]["spacing_sweeps"] == 10 * math.ceil(3.0 * tau / 10)
        a = st.run_attrs("swapmc")
        assert a["params"]["sweeps"] == lk["params"]["spacing_sweeps"] and a["params"]["tune_sweeps"] == 0
        assert s["chain_fs"] == lk["result"]["fs_between"] and s["lasted_many_tau"]
        assert not np.array_equal(_final(path).positions, _final(prev).positions)
    # the link carries the chain's delta and rule: the run makes no tuning of its own
    lk1 = Store(one, create=False).run_attrs(CHAIN_RUN)["params"]
    lk2 = Store(two, create=False).run_attrs(CHAIN_RUN)["params"]
    assert lk1["delta"] == lk2["delta"] and lk1["rule"] == lk2["rule"] == "settled-v2"
    # finished: read back, not run again (chain_prev is a location: a copy of it is the same task)
    t_run = Store(one, create=False).run_attrs("swapmc")["provenance"]["time"]
    moved = tmp_path / "elsewhere.h5"
    moved.write_bytes(first.read_bytes())
    again = prepare_task(dict(T, seed=1, chain_spacing=3.0, chain_prev=str(moved)), one)
    assert again["chain_fs"] == s1["chain_fs"]
    assert Store(one, create=False).run_attrs("swapmc")["provenance"]["time"] == t_run
    # the same store asked for another spacing, or for an independent preparation: refused
    with pytest.raises(ValueError, match="spacing"):
        prepare_task(dict(T, seed=1, chain_spacing=4.0, chain_prev=str(first)), one)
    with pytest.raises(ValueError, match="chain_spacing"):
        prepare_task(dict(T, seed=1), one)
    # a sample from it copies the preparation and its link, and goes on from its state
    sample = tmp_path / "sample.h5"
    sample_task(dict(T, seed=1, chain_spacing=3.0, chain_prev=str(first), prep=str(one), p0=1e-2, max_strain=4e-3,
                     step=2e-3, dphi0=1e-3, dphi_min=1e-5), sample)
    st = Store(sample, create=False)
    assert st.run_attrs(CHAIN_RUN)["params"] == Store(one, create=False).run_attrs(CHAIN_RUN)["params"]
    assert st.run_attrs("swapmc").get("copied_from") == str(one)
    assert st.run_attrs("sample")["result"]["chain_fs"] == s1["chain_fs"]


def test_a_link_that_did_not_decorrelate_is_refused(first, tmp_path):
    """chain_spacing far below one tau_alpha: F_s stays near 1, the preparation is refused with
    its message (nothing of it is used), and the message says what to do."""
    path = tmp_path / "short.h5"
    with pytest.raises(RuntimeError, match="NOT decorrelated.*raise chain_spacing"):
        prepare_task(dict(T, seed=1, chain_spacing=0.01, chain_prev=str(first)), path)
    lk = Store(path, create=False).run_attrs(CHAIN_RUN)
    assert lk["complete"] and not lk["result"]["independent"] and lk["result"]["fs_between"] > 0.5


_KILLED_LINK = r"""
import json, sys
from granshear.pipeline import prepare_task
from granshear.testing import kill_in_transaction
k, task, path = int(sys.argv[1]), json.loads(sys.argv[2]), sys.argv[3]
kill_in_transaction(k)
prepare_task(task, path)
"""


def _link_transactions(task, path):
    """How many store transactions (committing renames) a chain link makes, counted in-process."""
    import os

    real, count = os.replace, [0]

    def replace(a, b):
        count[0] += 1
        return real(a, b)

    os.replace = replace
    try:
        prepare_task(task, path)
    finally:
        os.replace = real
    return count[0]


def test_a_killed_link_resumes_bit_for_bit(first, tmp_path):
    """A chain link killed (SIGKILL) inside any store transaction -- its link record, the swap
    MC's checkpoints, the swap MC's end, the link's end, the preparation's record -- and made
    again is the uninterrupted link: the same final state bit for bit, F_s between the states,
    and link record."""
    import json
    import signal
    import subprocess
    import sys

    task = dict(T, seed=1, chain_spacing=3.0, chain_prev=str(first), key="prep_s1_chain")
    ref_path = tmp_path / "ref.h5"
    n_tx = _link_transactions(task, ref_path)
    ref = Store(ref_path, create=False)
    assert n_tx >= 5, n_tx  # (link created, swap MC started, >= 1 checkpoint, swap MC and link finished, record)
    for k in sorted({2, 3, n_tx // 2, n_tx - 2, n_tx - 1, n_tx}):
        path = tmp_path / f"killed{k}.h5"
        child = subprocess.run([sys.executable, "-c", _KILLED_LINK, str(k), json.dumps(task), str(path)],
                               capture_output=True, text=True, timeout=300)
        assert child.returncode == -signal.SIGKILL, (k, child.stderr[-2000:])
        st = Store(path, create=False)
        assert not (st.has_run("sample") and st.run_attrs("sample").get("complete")), k
        prepare_task(task, path)  # (made again: resumed where it stopped)
        st = Store(path, create=False)
        np.testing.assert_array_equal(_final(path).positions, _final(ref_path).positions, err_msg=f"kill {k}")
        np.testing.assert_array_equal(_final(path).diameters, _final(ref_path).diameters, err_msg=f"kill {k}")
        got, want = st.run_attrs(CHAIN_RUN), ref.run_attrs(CHAIN_RUN)
        assert got["params"] == want["params"] and got["result"] == want["result"], k
        timing = ("wall_time", "moves_per_second")  # (the only fields a resume may change)
        drop = lambda r: {key: v for key, v in r.items() if key not in timing}  # noqa: E731
        assert drop(st.run_attrs("swapmc")["result"]) == drop(ref.run_attrs("swapmc")["result"]), k


@pytest.mark.parametrize("change, words", [
    (dict(chain_prev=None), "needs chain_prev"),
    (dict(chain_spacing=0.0), "chain_spacing .* must be a number > 0"),
    (dict(chain_spacing=True), "chain_spacing"),
    (dict(min_tau=None), "needs phi_g and min_tau"),
    (dict(ladder_from=0.45), "exclude each other"),
    (dict(chain_prev="nowhere.h5"), "no such store"),
])
def test_bad_chain_input_names_the_key(first, tmp_path, change, words):
    task = dict(T, seed=1, chain_spacing=3.0, chain_prev=str(first))
    task.update(change)
    if "ladder_from" in change:
        task["ladder_prep"] = str(first)
    with pytest.raises(ValueError, match=words):
        prepare_task(task, tmp_path / "x.h5")


def test_chain_prev_must_be_this_chains_and_judged(first, tmp_path):
    """A store of another phi_g, or a preparation of fixed sweeps (no tau_alpha of a rule), is not
    a state this chain can continue from."""
    with pytest.raises(ValueError, match="not a preparation of this chain"):
        prepare_task(dict(T, phi_g=0.52, seed=1, chain_spacing=3.0, chain_prev=str(first)), tmp_path / "a.h5")
    fixed = tmp_path / "fixed.h5"
    prepare_task(dict(T, seed=5, min_tau=None, sweeps=500), fixed)
    with pytest.raises(ValueError, match="fixed sweeps"):
        prepare_task(dict(T, seed=6, chain_spacing=3.0, chain_prev=str(fixed)), tmp_path / "b.h5")


@pytest.fixture(scope="module")
def fig3(load_scene):
    return load_scene("fig3_yielding")


def test_fig3_chain_group_makes_one_chain_in_order(fig3, tmp_path):
    """groups[].chain_spacing: the first seed's preparation is the group's independent chain, each
    later seed's (prep_..._chain) continues the one before, made after it (stages) and pointed at
    it (chain_prev); --only selects the earlier states too; bad input names the key."""
    g = dict(phi_g=[0.50], p0=[1e-2], seeds=[0, 3], sweeps=[2000], max_sweeps=[200_000], chain_spacing=3.0,
             shared_jamming=False)
    p = dict(fig3.PRESETS["deep"], n=64, phi_g=[0.52], samples=1, sweeps=2000, min_tau=3.0, p0=[1e-2], step=5e-4,
             groups=[g])
    tasks = [t for t in fig3.tasks_for(p) if t["phi_g"] == 0.50]
    assert [fig3.prep_key(t) for t in tasks] == ["prep_phig0.5_s0", "prep_phig0.5_s1_chain", "prep_phig0.5_s2_chain"]
    keys = {fig3.prep_key(t) for t in tasks if fig3._is_rung_of(t, tasks, {"prep_phig0.5_s2_chain"})}
    assert keys == {"prep_phig0.5_s0", "prep_phig0.5_s1_chain"}
    calls = []

    def run(fn, ts, where, name):
        calls.append(sorted(t["key"] for t in ts))
        return [fn(t, tmp_path / "run" / "prep" / f"{t['key']}.h5") for t in ts]

    got = fig3.with_shared_preps(tasks, tmp_path / "run", run)
    assert calls == [["prep_phig0.5_s0"], ["prep_phig0.5_s1_chain"], ["prep_phig0.5_s2_chain"]]
    prep = tmp_path / "run" / "prep"
    assert [t.get("chain_prev") for t in got] == [None, str(prep / "prep_phig0.5_s0.h5"),
                                                 str(prep / "prep_phig0.5_s1_chain.h5")]
    lk = Store(prep / "prep_phig0.5_s1_chain.h5", create=False).run_attrs(CHAIN_RUN)
    assert lk["params"]["start"] == packing_digest(_final(prep / "prep_phig0.5_s0.h5"))
    # the estimate costs a chain state as chain_spacing tau_alpha, not a rule's equilibration
    tau = fig3.tau_alpha_guess(0.50)
    assert fig3.settled_prep_sweeps(tasks[1]) == (3.0 * tau, 3.0 * tau)
    for bad in (dict(g, chain_spacing=0), dict(g, chain_spacing="x"), dict(g, phi_g="none", sweeps=None)):
        bad = {k: v for k, v in bad.items() if v is not None}
        with pytest.raises(SystemExit, match=r"groups\[0\]\.(chain_spacing|sweeps|max_sweeps)"):
            fig3.tasks_for(dict(p, groups=[bad]))
    with pytest.raises(SystemExit, match=r"groups\[0\]\.chain_spacing"):
        fig3.tasks_for(dict(p, min_tau=None, groups=[{k: v for k, v in g.items() if k != "max_sweeps"}]))
