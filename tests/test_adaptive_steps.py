"""Event-resolved adaptive strain steps (issue 15, part 2): `aqs(..., max_step=...)`.

Fixture: the N = 48 2D packing of tests/data (P ~ 7, "over-compressed" side), sheared to
eps = 0.03 with step 1e-4: two stress drops larger than 1 % of max sigma (at eps = 0.0071 and
0.0289 in the fixed-step run).
"""
from pathlib import Path

import numpy as np
import pytest

from granshear import shear
from granshear.packing import Packing
from granshear.store import Store

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def runs():
    z = np.load(DATA / "shear_reference.npz")
    p = Packing(positions=z["positions"], diameters=z["diameters"], box=z["box"], tilt=z["tilt"], d=2)
    fixed = shear.aqs(p, 0.03, 1e-4)
    adaptive = shear.aqs(p, 0.03, 1e-4, max_step=2e-3)
    return p, fixed, adaptive


def _drops(r, frac):
    big = -frac * r.stress.max()
    k = np.where(np.diff(r.stress) < big)[0]
    return r.strain[k + 1], np.diff(r.strain)[k]


def test_adaptive_finds_every_drop_at_the_same_strain(runs):
    p, fixed, ad = runs
    ef, _ = _drops(fixed, 0.01)
    ea, width = _drops(ad, 0.01)
    assert len(ef) >= 2
    assert len(ea) == len(ef)
    np.testing.assert_allclose(ea, ef, rtol=0, atol=1e-4 + 1e-12)  # located within one fine step
    np.testing.assert_allclose(width, 1e-4, rtol=1e-9)          # crossed in one fine step, both sides kept
    assert set(np.round(ea, 12)) <= set(np.round(fixed.strain, 12))


def test_adaptive_curve_is_a_subset_of_the_fixed_path(runs):
    p, fixed, ad = runs
    fi = ad.log["fine_index"]
    np.testing.assert_array_equal(ad.strain, fixed.strain[fi])   # the same floats
    first_event = np.argmax(ad.log["event"] > 0)
    shared = slice(0, int(first_event))
    np.testing.assert_allclose(ad.stress[shared], fixed.stress[fi][shared], rtol=1e-8,
                               atol=1e-8 * fixed.stress.max())
    # here the paths never part: the whole curve agrees
    assert np.max(np.abs(ad.stress - fixed.stress[fi])) < 1e-8 * fixed.stress.max()
    assert np.all(np.diff(fi) >= 1) and np.max(np.diff(fi)) == 20   # grew to max_step / step


def test_adaptive_costs_at_most_a_third_of_the_minimisations(runs):
    p, fixed, ad = runs
    assert ad.log["trials"].sum() <= fixed.n_steps / 3
    assert ad.log["trial_iterations"].sum() < fixed.iterations.sum()
    assert ad.log["event"].sum() >= 2


def test_killed_adaptive_run_resumes_bit_for_bit(runs, tmp_path):
    """The controller's state travels in the checkpoint: a run stopped after 25 accepted rows
    (flush_every 10: checkpoint at row 20, rows to 25 stored) resumes to the same curve."""
    p, _, ad = runs
    st = Store(tmp_path / "a.h5")

    class Stop(Exception):
        pass

    def stop(s):
        if s.index == 25:
            raise Stop

    kw = dict(max_step=2e-3, flush_every=10, flush_seconds=1e-9, store=st, run="a")
    ref = shear.aqs(p, 0.03, 1e-4, max_step=2e-3, flush_every=10)
    with pytest.raises(Stop):
        shear.aqs(p, 0.03, 1e-4, observers=[stop], **kw)
    assert st.run_attrs("a")["last_complete_step"] == 25
    res = shear.aqs(p, 0.03, 1e-4, **kw)
    assert res.resumed_from == 20
    for col in ("strain", "stress", "pressure", "energy", "fine_index", "trials", "event"):
        np.testing.assert_array_equal(res.log[col], ref.log[col], err_msg=col)
    with pytest.raises(ValueError, match="controller"):                 # other thresholds: another run
        shear.aqs(p, 0.03, 1e-4, max_step=2e-3, stress_drop=1e-2, store=st, run="a", flush_every=10)
    with pytest.raises(ValueError, match="controller"):                 # fixed steps: another run
        shear.aqs(p, 0.03, 1e-4, store=st, run="a", flush_every=10)
    fixed = Store(tmp_path / "f.h5")                                    # and the other way round
    shear.aqs(p, 2e-3, 1e-4, store=fixed, run="f", flush_every=10)
    with pytest.raises(ValueError, match="controller"):
        shear.aqs(p, 2e-3, 1e-4, max_step=1e-3, store=fixed, run="f", flush_every=10)


@pytest.mark.parametrize("kw,match", [
    (dict(max_step=5e-5), r"max_step \(5e-05\) must be >= step"),
    (dict(max_step=float("nan")), "max_step"),
    (dict(max_step=1e-3, stress_drop=-1), "stress_drop"),
    (dict(max_step=1e-3, work_rtol=float("inf")), "work_rtol"),
    (dict(max_step=1e-3, grow_after=0), "grow_after"),
    (dict(max_step=1e-3, snapshot_strains=[0.01]), "snapshot_strains"),
])
def test_bad_adaptive_input(runs, kw, match):
    p = runs[0]
    with pytest.raises(ValueError, match=match):
        shear.aqs(p, 0.03, 1e-4, **kw)


def test_max_step_longer_than_a_cycle_leg_is_refused(runs):
    p = runs[0]
    with pytest.raises(ValueError, match="max_step .* longer than a leg"):
        shear.cycle(p, 1e-3, 1e-4, max_step=2e-3)


def test_noise_level_on_a_non_uniform_grid():
    """White noise of known size on a smooth curve sampled with steps 1..20 x 1e-4 (an
    adaptive path): the estimate is the noise, as it is on a uniform grid."""
    from granshear.analysis.yielding import noise_level

    rng = np.random.default_rng(0)
    x = np.cumsum(rng.choice([1, 2, 4, 8, 16, 20], size=4000)) * 1e-4
    y = np.sin(3 * x) + 1e-3 * rng.standard_normal(x.size)
    assert noise_level(y, x) == pytest.approx(1e-3, rel=0.06)
    xu = np.arange(4000) * 1e-3
    yu = np.sin(3 * xu) + 1e-3 * rng.standard_normal(xu.size)
    assert noise_level(yu, xu) == pytest.approx(noise_level(yu), rel=1e-12)
    assert noise_level(yu) == pytest.approx(1e-3, rel=0.06)


def test_analysis_of_adaptive_curves(runs):
    """Averages use the union of the curves' strains (linear interpolation in between): an
    adaptive and a fixed curve of one packing average to the fixed curve at the adaptive
    strains; the breaking point is the same."""
    from granshear.analysis.curves import average_curves
    from granshear.analysis.yielding import breaking_points

    p, fixed, ad = runs
    avg = average_curves([(ad.strain, ad.stress), (fixed.strain, fixed.stress)])
    np.testing.assert_array_equal(avg.strain, fixed.strain)
    on = np.isin(avg.strain, ad.strain)
    np.testing.assert_allclose(avg.mean[on], fixed.stress[on], rtol=0, atol=1e-8 * fixed.stress.max())
    bf, ba = breaking_points([(fixed.strain, fixed.stress)]), breaking_points([(ad.strain, ad.stress)])
    assert ba.eps_b[0] == pytest.approx(bf.eps_b[0], abs=1e-12)
    assert ba.drop[0] == pytest.approx(bf.drop[0], rel=1e-6)


def _step(strain, stress, energy, pressure, n=100, box=(5.0, 5.0, 4.0)):
    from types import SimpleNamespace

    return SimpleNamespace(strain=strain, stress=stress, energy=energy, pressure=pressure, iterations=1,
                           packing=SimpleNamespace(n=n, box=np.array(box)))


@pytest.mark.parametrize("after,event", [
    (_step(1e-3, 1.0 + 1e-3, 1e-4 + 100.0 * 1.0005 * 1e-3 / 100, 1.0), False),      # elastic: dU = V sigma de
    (_step(1e-3, 0.99, 1e-4 + 100.0 * 0.995 * 1e-3 / 100, 1.0), True),              # stress drop
    (_step(1e-3, 1.0 + 1e-3, 1e-4, 1.0), True),                                     # work check: energy lost
    (_step(1e-3, 1.0 + 1e-3, 1e-20, 1e-9), True),                                   # unjammed after the step
])
def test_event_criteria(after, event):
    """The three event criteria of AdaptiveSteps on hand-made states (V = 100, N = 100)."""
    c = shear.AdaptiveSteps(1e-4, 1e-3)
    c.plan([0.0, 0.01])
    c.i, c.pending = 0, 10
    before = _step(0.0, 1.0, 1e-4, 1.0)
    assert c._event(before, after) is event


def test_unjammed_round_off_is_not_an_event():
    c = shear.AdaptiveSteps(1e-4, 1e-3)
    c.plan([0.0, 0.01])
    c.i, c.pending = 0, 10
    before, after = _step(0.0, 3e-10, 1e-24, 2e-10), _step(1e-3, -2e-10, 2e-24, 1e-10)
    assert c._event(before, after) is False
