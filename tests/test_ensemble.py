"""Dask ensembles: a 3-sample ensemble on a 2-worker LocalCluster equals the serial run; finished
samples are skipped on a re-run."""
import numpy as np
import pytest

from granshear.ensemble import quench_task, run_ensemble

TASKS = [dict(key=f"s{s}", n=24, d=3, phi_start=0.62, p0=1e-2, seed=s, dphi0=1e-3, dphi_min=1e-5)
         for s in range(3)]


def test_local_cluster_matches_serial(tmp_path):
    serial = run_ensemble(quench_task, TASKS, tmp_path / "serial", serial=True, progress=False)
    par = run_ensemble(quench_task, TASKS, tmp_path / "dask", n_workers=2, progress=False)
    for a, b in zip(serial, par):
        assert a["key"] == b["key"]
        assert a["phi_j"] == pytest.approx(b["phi_j"], rel=0, abs=0)  # deterministic per seed
        assert a["pressure"] == pytest.approx(b["pressure"], rel=1e-12)
    assert len({r["phi_j"] for r in serial}) == 3  # independent samples differ


def test_rerun_skips_finished_samples(tmp_path):
    first = run_ensemble(quench_task, TASKS[:2], tmp_path, serial=True, progress=False)
    again = run_ensemble(quench_task, TASKS[:2], tmp_path, serial=True, progress=False)
    assert all(r.get("skipped") for r in again)
    assert np.allclose([r["phi_j"] for r in first], [r["phi_j"] for r in again])


def test_tasks_need_unique_keys(tmp_path):
    with pytest.raises(ValueError, match="unique 'key'"):
        run_ensemble(quench_task, [dict(TASKS[0]), dict(TASKS[0])], tmp_path, serial=True)


def _fails_on_s1(task, path):
    if task["key"] == "s1":
        from granshear.store import Store

        Store(path).create_run("sample", "sample", {}, overwrite=True)  # (its lock is held from here, as a sample's is)
        raise ValueError("s1 does not converge")
    return quench_task(task, path)


@pytest.mark.parametrize("serial", [True, False])
def test_a_failing_sample_does_not_cancel_the_others(tmp_path, serial):
    """One sample raising (as a NotConvergedError would) lets the others run to the end and be
    stored; then its own exception is raised, with a note naming it, and a re-run skips the
    finished samples and fails the same way. The failed sample's lock is given up although the
    process that ran it lives on (here: this one, serial), so it is neither reported as under way
    nor locked against the run that resumes it."""
    from granshear.ensemble import sample_is_complete
    from granshear.storelock import writer

    with pytest.raises(ValueError, match="s1 does not converge") as info:
        run_ensemble(_fails_on_s1, TASKS, tmp_path, serial=serial, n_workers=2, progress=False)
    assert any("1 of the 3 samples run failed (s1: ValueError" in n for n in info.value.__notes__)
    assert [sample_is_complete(tmp_path / f"s{s}.h5", "sample") for s in range(3)] == [True, False, True]
    assert writer(tmp_path / "s1.h5") == {}
    with pytest.raises(ValueError, match="s1 does not converge") as again:
        run_ensemble(_fails_on_s1, TASKS, tmp_path, serial=True, progress=False)
    assert any("1 of the 1 samples run failed" in n for n in again.value.__notes__)


def _budgeted(task, path):  # a task carrying a minimiser budget (as the AQS samples' aqs_maxiter)
    return quench_task({k: v for k, v in task.items() if k != "aqs_maxiter"}, path)


def test_a_finished_sample_is_reused_under_another_budget_only(tmp_path):
    """The iteration budget (pipeline.BUDGET_KEYS) is not compared with a finished sample's
    task; any other key still is."""
    tasks = [dict(TASKS[0], aqs_maxiter=10)]
    first = run_ensemble(_budgeted, tasks, tmp_path, serial=True, progress=False)
    again = run_ensemble(_budgeted, [dict(tasks[0], aqs_maxiter=20)], tmp_path, serial=True, progress=False)
    assert again[0].get("skipped") and again[0]["phi_j"] == first[0]["phi_j"]
    with pytest.raises(ValueError, match=r"another task \(differ: \['p0'\]"):
        run_ensemble(_budgeted, [dict(tasks[0], aqs_maxiter=20, p0=1.0)], tmp_path, serial=True, progress=False)
