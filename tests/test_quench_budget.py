"""The quench's FIRE iteration budget is a budget, not identity (granshear.quench.fire_differences):
a quench or jamming search that stopped on a minimisation which ran out of ``maxiter`` resumes
from its last checkpoint with a larger budget and is then, bit for bit, the quench made with the
larger budget from the start; the run keeps its params and records the change
(``budget_changes``); anything else that differs is still refused, naming the FIRE field. Through
the pipeline the budget is task key ``quench_maxiter`` (BUDGET_KEYS): the failure's note names it.

Case (tests/test_quench_resume.py's): N = 24, 2D, dphi0 = 1e-3, 48 minimisations, checkpoints
every 3. The small budget is chosen from the reference's own log: one iteration more than the
largest minimisation before the first one after minimisation 6 that needs more, so everything
before that one converges exactly as in the reference (no restart: restarts = 0) and it fails.
"""
import numpy as np
import pytest

from granshear import quench as gq
from granshear.jamming_search import jamming_search
from granshear.lammps_runtime import FireParams, NotConvergedError
from granshear.packing import random_packing
from granshear.store import Store

KW = dict(dphi0=1e-3, dphi_min=1e-5, checkpoint_every=3)


def _start():
    return random_packing(24, 2, 0.80, seed=4)


@pytest.fixture(scope="module")
def reference():
    return gq.quench(_start(), 1e-2, **KW)


def _budget(ref):
    """(maxiter that the first record-breaking minimisation after index 6 exceeds, its index)."""
    it = np.asarray(ref.log["iterations"])
    for j in range(7, len(it)):
        if it[j] >= it[:j].max() + 2:
            return int(it[:j].max()) + 1, j
    pytest.fail(f"no minimisation after index 6 needs more iterations than every one before it: {it.tolist()}")


def _same(a, b):
    assert a.phi_j == b.phi_j and a.pressure == b.pressure and a.n_minimizations == b.n_minimizations
    assert a.iterations == b.iterations
    np.testing.assert_array_equal(a.packing.positions, b.packing.positions)
    np.testing.assert_array_equal(a.packing_jammed.positions, b.packing_jammed.positions)
    for col in gq.LOG_KEYS:
        np.testing.assert_array_equal(a.log[col], b.log[col], err_msg=col)


def test_quench_out_of_budget_resumes_with_a_larger_one_bit_for_bit(tmp_path, reference):
    maxiter, j = _budget(reference)
    st = Store(tmp_path / "q.h5")
    with pytest.raises(NotConvergedError, match=f"budget maxiter = {maxiter} was used up"):
        gq.quench(_start(), 1e-2, store=st, maxiter=maxiter, restarts=0, **KW)
    a = st.run_attrs("quench")
    assert not a["complete"] and a["params"]["fire"]["maxiter"] == maxiter
    kept = len(st.read_log("quench")["phase"])
    assert kept == 3 * (j // 3) and kept > 0  # (the last checkpoint before minimisation j)
    # the same budget fails the same way (the path is deterministic from the checkpoint)
    with pytest.raises(NotConvergedError, match="was used up"):
        gq.quench(_start(), 1e-2, store=st, resume=True, maxiter=maxiter, restarts=0, **KW)
    assert "budget_changes" not in st.run_attrs("quench")
    res = gq.quench(_start(), 1e-2, store=st, resume=True, **KW)  # (FireParams' default budget)
    _same(res, reference)
    a = st.run_attrs("quench")
    assert a["complete"] and a["params"]["fire"]["maxiter"] == maxiter  # (the params it was started with)
    (change,) = a["budget_changes"]
    assert change["from_step"] == kept
    assert change["budget"] == dict(maxiter=FireParams.maxiter, restarts=FireParams.restarts)


def test_other_fire_fields_are_still_identity(tmp_path, reference):
    maxiter, _ = _budget(reference)
    st = Store(tmp_path / "q.h5")
    with pytest.raises(NotConvergedError):
        gq.quench(_start(), 1e-2, store=st, maxiter=maxiter, restarts=0, **KW)
    with pytest.raises(ValueError, match=r"differ: \['fire.tol'\]; stored \{'fire.tol': 1e-11\}"):
        gq.quench(_start(), 1e-2, store=st, resume=True, tol=1e-10, **KW)
    with pytest.raises(ValueError, match=r"differ: \['dphi0'\]"):
        gq.quench(_start(), 1e-2, store=st, resume=True, **dict(KW, dphi0=2e-3))
    assert gq.fire_differences(dict(a=1, fire=dict(min_style="fire", maxiter=5, tol=1.0)),
                               dict(a=1, fire=dict(min_style="fire", maxiter=7, tol=1.0))) == []
    assert gq.fire_differences(dict(a=1, fire=dict(min_style="fire", maxiter=5)),
                               dict(a=2, fire=dict(min_style="fire", maxiter=5, dt=0.1))) == ["a", "fire.dt"]


def test_search_out_of_budget_resumes_and_serves_the_quench(tmp_path, reference):
    """The jamming search the same way; the quench that takes it over (made with the default
    budget) is the reference bit for bit: a search of another budget is the same search."""
    maxiter, j = _budget(reference)
    n_search = list(reference.log["phase"]).count("jam")
    if j >= n_search:
        pytest.skip(f"the budget's first failure ({j}) is not in the search ({n_search} minimisations)")
    st = Store(tmp_path / "s.h5")
    with pytest.raises(NotConvergedError, match="was used up"):
        jamming_search(_start(), store=st, maxiter=maxiter, restarts=0, **KW)
    js = jamming_search(_start(), store=st, resume=True, **KW)
    assert js.phi_j == reference.phi_j and st.run_attrs("jamming")["budget_changes"][0]["from_step"] == 3 * (j // 3)
    again = jamming_search(_start(), store=st, resume=True, maxiter=maxiter, **KW)  # (complete: read back)
    assert again.wall_time == js.wall_time
    _same(gq.quench(_start(), 1e-2, search=again, **KW), reference)


# ---------------------------------------------------------------- through the pipeline
BASE = dict(n=24, d=2, phi_g=None, phi_start=0.80, seed=4, p0=1e-2, max_strain=0.002, step=1e-3, dphi0=1e-3,
            dphi_min=1e-5, dphi_p=1e-5, quench_checkpoint_every=3)


def test_pipeline_key_quench_maxiter(tmp_path):
    """A sample whose quench runs out of quench_maxiter (10 iterations: its first minimisation,
    fresh restarts and all) fails with a note naming the key; the same task with the default
    budget resumes it in the same store (not refused: a budget) and is the sample made with the
    default from the start; bad values are refused naming the key."""
    from granshear.pipeline import sample_task

    for bad in (0, 2.5, True, "1e6"):
        with pytest.raises(ValueError, match="quench_maxiter must be None"):
            sample_task(dict(BASE, key="x", quench_maxiter=bad), tmp_path / "x.h5")
    path = tmp_path / "a.h5"
    with pytest.raises(NotConvergedError, match="budget maxiter = 10 was used up") as info:
        sample_task(dict(BASE, key="a", quench_maxiter=10), path)
    note = "\n".join(getattr(info.value, "__notes__", []))
    assert "task key quench_maxiter (now 10; a scene: --set quench_maxiter=100)" in note
    assert "every 3 minimisations" in note
    got = sample_task(dict(BASE, key="a"), path)
    own = sample_task(dict(BASE, key="b"), tmp_path / "b.h5")
    assert got["phi_j"] == own["phi_j"] and got["stress_max"] == own["stress_max"]
    sa, sb = Store(path, create=False), Store(tmp_path / "b.h5", create=False)
    for col in gq.LOG_KEYS:
        np.testing.assert_array_equal(sa.read_log("quench")[col], sb.read_log("quench")[col], err_msg=col)
    assert sa.run_attrs("sample")["params"]["quench_maxiter"] == 10  # (the task as started; a budget)
    assert "quench_maxiter" not in sb.run_attrs("sample")["params"]


def test_fig3_carries_quench_maxiter_where_not_the_default(load_scene, tmp_path):
    """fig3 tasks (grid, groups and the preparations made from them) carry quench_maxiter only
    where the preset's value is not FireParams' default (the reference preset's 1e7), so every
    stored task of the other presets is unchanged; a run folder resumed with another value
    records it as a budget change instead of refusing; a bad value names the parameter."""
    from granshear.workflow import _checked, prepare_out

    fig3 = load_scene("fig3_yielding")
    for name, p in fig3.PRESETS.items():
        tasks = fig3.tasks_for(p)
        want = None if p["quench_maxiter"] == FireParams.maxiter else p["quench_maxiter"]
        assert all(t.get("quench_maxiter") == want for t in tasks), name
    assert fig3.PRESETS["reference"]["quench_maxiter"] == 10_000_000
    assert all("quench_maxiter" not in t for t in fig3.tasks_for(fig3.PRESETS["deep"]))
    ref = fig3.tasks_for(fig3.PRESETS["reference"])
    seen = []
    fig3.with_shared_preps(ref, tmp_path, lambda fn, ts, where, run_name: seen.extend(ts))
    assert seen and all(t["quench_maxiter"] == 10_000_000 for t in seen)  # (the searches made in prep/)
    out = tmp_path / "run"
    p = dict(fig3.PRESETS["small"], preset="small")
    prepare_out(out, dict(p, quench_maxiter=1_000_000))
    (out / "result.txt").write_text("a result")
    prepare_out(out, dict(p, quench_maxiter=5_000_000))
    import json

    pj = json.loads((out / "params.json").read_text())
    assert pj["budget_changes"][-1]["quench_maxiter"] == [1_000_000, 5_000_000]
    with pytest.raises(SystemExit, match="quench_maxiter"):
        _checked(dict(quench_maxiter=0), fig3.PRESETS["small"], "--set")
