"""equilibrate_until / sample_chain (granshear.swapmc.chain): tau_alpha-driven swap-MC chains.

Systems: N = 64-128 hard spheres at phi = 0.50 (tau_alpha ~ 200-400 sweeps with window 0.2;
measured here: N = 128, 5 seeds, 2.4-3.4e3 production sweeps: tau_alpha = 284-362, i.e. a
single run's tau_alpha scatters by ~15 %, which sets the tolerances below).
"""
import math

import numpy as np
import pytest

from granshear.store import Store
from granshear.swapmc import equilibrate, equilibrate_until, sample_chain
from granshear.swapmc.diagnostics import msd_fs

KW = dict(swap_window=0.2, tune_sweeps=1000, first_sweeps=1000, max_sweeps=100_000)


def test_one_chunk_is_equilibrate_itself():
    """tau_alpha reached in the first chunk: the chain is equilibrate's run, same n_tau exactly."""
    r = equilibrate_until(128, 3, 0.50, 2.0, seed=3, swap_window=0.2, tune_sweeps=1000, first_sweeps=2000)
    s = equilibrate(128, 3, 0.50, 2000, seed=3, tune_sweeps=1000, swap_window=0.2)
    assert r.success and r.status == 0 and len(r.chunks) == 1
    assert r.n_tau == s.n_tau >= 2.0 and r.tau_alpha == s.tau_alpha
    np.testing.assert_array_equal(r.packing.positions, s.packing.positions)
    assert r.sweeps == 3000 and r.production_sweeps == r.counted_sweeps == 2000
    assert abs(r.z_sigma) < 3 and r.compressibility == s.compressibility  # equilibrium fluid: Z = BMCSL


def test_reaches_min_tau_and_agrees_with_one_long_run():
    """Several chunks (continued at the tuned delta, no re-tuning): n_tau >= min_tau, and the
    chain's tau_alpha (the largest of its chunks) agrees with one equilibrate run of the same
    production length, within the ~15 % scatter of tau_alpha at this N (3 seeds)."""
    ratios = []
    for seed in range(3):
        r = equilibrate_until(128, 3, 0.50, 8.0, seed=seed, **KW)
        assert r.success and r.n_tau >= 8.0 and len(r.chunks) >= 2
        assert all(c["tune_sweeps"] == 0 and c["delta"] == r.chunks[0]["delta"] for c in r.chunks[1:])
        assert r.tau_alpha == max(c["tau_alpha"] for c in r.chunks if math.isfinite(c["tau_alpha"]))
        assert r.n_tau == pytest.approx(r.counted_sweeps / r.tau_alpha)
        s = equilibrate(128, 3, 0.50, r.production_sweeps, seed=seed, tune_sweeps=1000, swap_window=0.2)
        assert 150 < s.tau_alpha < 600  # the fluid at phi = 0.50 (N = 128: ~320 sweeps)
        ratios.append(r.n_tau / s.n_tau)
    # the chain is conservative (largest chunk tau_alpha): at most slightly above, never far below
    assert all(0.65 < x < 1.2 for x in ratios), ratios
    assert 0.75 < np.mean(ratios) < 1.1, ratios


def test_max_sweeps_too_small_is_not_success():
    r = equilibrate_until(64, 3, 0.55, 3.0, seed=1, swap_window=0.2, tune_sweeps=100, first_sweeps=500,
                          max_sweeps=1500)
    assert r.status == 1 and not r.success and r.sweeps <= 1500
    assert "NOT reached" in r.message and "max_sweeps = 1500" in r.message
    with pytest.raises(RuntimeError, match="NOT reached"):
        r.check()
    # tau_alpha measured but too few of them covered
    r = equilibrate_until(128, 3, 0.50, 20.0, seed=0, swap_window=0.2, tune_sweeps=1000, first_sweeps=1000,
                          max_sweeps=4000)
    assert r.status == 1 and math.isfinite(r.tau_alpha) and r.n_tau < 20 and r.sweeps == 4000
    assert "tau_alpha covered" in r.message
    # and no samples are drawn from an unequilibrated chain
    s = sample_chain(64, 3, 0.55, 3, seed=1, swap_window=0.2, tune_sweeps=100, first_sweeps=500, max_sweeps=1500)
    assert s.status == 1 and not s.packings and "no samples" in s.message


@pytest.mark.parametrize("kw,match", [
    (dict(min_tau=0.0), "min_tau .* > 0"), (dict(min_tau=-1.0), "min_tau"), (dict(min_tau=float("nan")), "min_tau"),
    (dict(first_sweeps=0), "first_sweeps must be an integer >= 1"),
    (dict(first_sweeps=1000, tune_sweeps=200, max_sweeps=900), r"max_sweeps must be an integer >= .* = 1200"),
])
def test_bad_input_equilibrate_until(kw, match):
    with pytest.raises(ValueError, match=match):
        equilibrate_until(64, 3, 0.5, **kw)


@pytest.mark.parametrize("kw,match", [
    (dict(samples=0), "samples must be an integer >= 1"), (dict(samples=2.5), "samples"),
    (dict(samples=2, spacing_tau=0.0), "spacing_tau .* > 0"), (dict(samples=2, spacing_tau=-2.0), "spacing_tau"),
    (dict(samples=2, min_tau=0.0), "min_tau"),
    (dict(samples=2, first_sweeps=500, max_sweeps=100), "max_sweeps must be"),
])
def test_bad_input_sample_chain(kw, match):
    with pytest.raises(ValueError, match=match):
        sample_chain(64, 3, 0.5, **kw)


SC = dict(swap_window=0.2, tune_sweeps=500, first_sweeps=1000, max_sweeps=50_000, checkpoint_every=100)


def _min_image_fs(a, b, k):
    dr = b.positions - a.positions
    dr -= a.box * np.round(dr / a.box)
    return msd_fs(dr, k, 3)[1]


def test_chain_samples_independent_and_resume_bit_for_bit(tmp_path):
    full = sample_chain(64, 3, 0.50, 4, 2.0, 3.0, seed=5, store=Store(tmp_path / "a.h5"), run_name="c", **SC)
    assert full.success and full.independent and len(full.packings) == 4 and len(full.fs_between) == 3
    assert np.all(full.fs_between < np.exp(-1)) and np.all(full.fs_between > -0.1)
    assert full.spacing_sweeps >= 2.0 * full.equilibration.tau_alpha
    assert full.sweeps == full.equilibration.sweeps + 3 * full.spacing_sweeps
    # the unwrapped one-origin F_s equals the minimum-image one wherever no particle moved > L/2
    for j in range(3):
        a, b = full.packings[j], full.packings[j + 1]
        dr = b.positions - a.positions
        if np.all(np.abs(dr - a.box * np.round(dr / a.box)) < 0.4 * a.box):
            assert full.fs_between[j] == pytest.approx(_min_image_fs(a, b, full.k_peak[j]), abs=1e-9)
    # killed twice (in the equilibration's tuning, then in the middle of the 2nd spacing) and resumed
    sb = Store(tmp_path / "b.h5")
    p1 = sample_chain(64, 3, 0.50, 4, 2.0, 3.0, seed=5, store=sb, run_name="c", stop_after=300, **SC)
    assert p1.status == 2 and not p1.packings and "call again" in p1.message
    mid = full.equilibration.sweeps + full.spacing_sweeps + full.spacing_sweeps // 2
    p2 = sample_chain(64, 3, 0.50, 4, 2.0, 3.0, seed=5, store=sb, run_name="c", stop_after=mid, **SC)
    assert p2.status == 2 and len(p2.packings) == 2
    res = sample_chain(64, 3, 0.50, 4, 2.0, 3.0, seed=5, store=sb, run_name="c", **SC)
    assert res.success and res.names == full.names
    for x, y in zip(res.packings, full.packings):
        np.testing.assert_array_equal(x.positions, y.positions)
        np.testing.assert_array_equal(x.diameters, y.diameters)
    np.testing.assert_array_equal(res.fs_between, full.fs_between)
    assert res.equilibration.n_tau == full.equilibration.n_tau
    np.testing.assert_array_equal(sb.read_packing(res.names[-1]).positions, full.packings[-1].positions)
    assert sb.run_attrs("c")["complete"] and sb.run_attrs("c")["result"]["fs_between"] == full.fs_between.tolist()
    # stored runs are never replaced by a call with other parameters
    with pytest.raises(ValueError, match="other parameters"):
        sample_chain(64, 3, 0.50, 5, 2.0, 3.0, seed=5, store=sb, run_name="c", **SC)
    with pytest.raises(ValueError, match="other parameters"):
        equilibrate_until(64, 3, 0.50, 4.0, seed=5, store=sb, run_name="c.eq",
                          **{k: v for k, v in SC.items()})


def test_too_close_samples_are_flagged():
    """spacing 0.2 tau_alpha: F_s between consecutive samples stays above 1/e -> status 3."""
    s = sample_chain(64, 3, 0.50, 3, 0.2, 3.0, seed=2, **{k: v for k, v in SC.items() if k != "checkpoint_every"})
    assert s.status == 3 and not s.success and not s.independent
    assert np.all(s.fs_between > np.exp(-1)) and "NOT decorrelated" in s.message


def test_stationarity_check_flags_drift_and_needs_two_chunks():
    from granshear.swapmc import stationarity

    c = lambda z, e: dict(compressibility=z, compressibility_error=e)  # noqa: E731
    assert stationarity([c(20.0, 0.1)], 3.0)[0] is False  # one chunk: nothing to compare
    ok, drift, msg = stationarity([c(20.0, 0.1), c(20.2, 0.1)], 3.0)
    assert ok and drift == pytest.approx(0.2 / math.hypot(0.1, 0.1))
    ok, drift, msg = stationarity([c(20.0, 0.1), c(19.0, 0.1)], 3.0)  # aging: Z relaxing down
    assert not ok and drift < -3 and "allowed 3" in msg
    assert stationarity([c(20.0, 0.0), c(20.0, 0.0)], 3.0)[0] is False  # no error bars


def test_stationary_chain_has_two_agreeing_chunks_or_says_why_not():
    """stationary_sigma: an equilibrium fluid (phi = 0.50) passes with >= 2 chunks whose Z
    agree; an impossible tolerance runs into max_sweeps and says 'NOT stationary', never success."""
    r = equilibrate_until(64, 3, 0.50, 3.0, seed=4, stationary_sigma=3.0, **KW)
    assert r.success and len(r.chunks) >= 2 and abs(r.z_drift_sigma) <= 3.0 and "stationary" in r.message
    plain = equilibrate_until(64, 3, 0.50, 3.0, seed=4, **KW)
    strip = lambda cs: [(c["seed"], c["sweeps"], c["compressibility"]) for c in cs]  # noqa: E731
    assert len(r.chunks) >= len(plain.chunks)  # the same chain, continued until stationary
    assert strip(r.chunks[:len(plain.chunks)]) == strip(plain.chunks)
    bad = equilibrate_until(64, 3, 0.50, 3.0, seed=4, stationary_sigma=1e-9, swap_window=0.2, tune_sweeps=1000,
                            first_sweeps=1000, max_sweeps=6000)
    assert bad.status == 1 and not bad.success and "NOT stationary" in bad.message
    with pytest.raises(ValueError, match="stationary_sigma"):
        equilibrate_until(64, 3, 0.50, 3.0, stationary_sigma=-1.0)
