"""The comparison functions of the AQS fidelity atlas (benchmarks/aqs_fidelity_metrics.py) on
synthetic curves: the curve distance in standard errors is ~1 for two independent draws of the
same noisy ensemble, 0 for the same curves, large for a shifted ensemble; a non-uniform strain
grid is interpolated exactly onto the reference grid; unjamming/re-jamming strains."""
import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import aqs_fidelity_metrics as m  # noqa: E402

GRID = np.linspace(0.0, 0.1, 1001)


def draw(rng, n, shift=0.0, grid=GRID, noise=0.05):
    """n noisy 'stress-strain' curves: sigma = eps^1.5 * 10 + shift + white noise (sd ``noise``)."""
    return [(grid, 10 * grid ** 1.5 + shift + noise * rng.standard_normal(grid.size)) for _ in range(n)]


def test_independent_draws_distance_is_one():
    rng = np.random.default_rng(1)
    d = [m.curve_distance_over_sem(draw(rng, 6), draw(rng, 6), GRID)["total"] for _ in range(20)]
    # rms of z ~ N(0, 1) over 1001 independent points -> 1 (the t-like ratio with 6 samples: a
    # bit above 1, E[z^2] = (n-1)/(n-3) for equal n, = 1.67 for n = 6, rms ~ 1.1-1.3)
    assert 0.9 < np.mean(d) < 1.4, d


def test_identical_curves_distance_zero_and_shift_large():
    rng = np.random.default_rng(2)
    ref = draw(rng, 6)
    r = m.curve_distance_over_sem(ref, ref, GRID)
    assert r["total"] == 0.0
    # a shift of 5 SEMs (SEM = 0.05 / sqrt(6) = 0.02) of an independent draw
    sh = m.curve_distance_over_sem(ref, draw(rng, 6, shift=5 * 0.05 / math.sqrt(6)), GRID)
    assert sh["total"] > 3.0
    # windows cover the range and are each large
    assert sh["windows"][0]["lo"] == 0.0 and sh["windows"][-1]["hi"] == pytest.approx(0.1)
    assert all(w["distance"] > 2.0 for w in sh["windows"] if w["points"] > 20)


def test_nonuniform_grid_onto_reference_grid():
    # a piecewise-linear curve sampled on a non-uniform grid (coarse, then fine around a drop)
    x = np.concatenate([np.linspace(0, 0.05, 6), np.linspace(0.0501, 0.06, 100), np.linspace(0.062, 0.1, 20)])
    f = lambda e: np.where(e < 0.055, 3 * e, 3 * e - 0.05)  # noqa: E731  drop of 0.05 at 0.055
    y = f(x)
    g = m.on_grid(x, y, GRID)
    inside = (GRID <= 0.05) | (GRID >= 0.0551)
    assert np.allclose(g[inside], f(GRID[inside]), atol=1e-12)  # linear pieces are reproduced exactly
    # outside the curve's range: NaN
    assert np.all(np.isnan(m.on_grid(x[:10], y[:10], GRID)[GRID > x[9] + 1e-9]))
    with pytest.raises(ValueError, match="increasing"):
        m.on_grid(x[::-1], y, GRID)


def test_coarse_variant_of_same_curves_is_close():
    # the same smooth curves sampled at a 20x coarser step: small distance (interpolation error
    # only: f'' h^2 / 8 = 5e-6 a against an SEM of ~0.04 a eps). NOTE: for eps^1.5, whose
    # curvature diverges at eps = 0 while the SEM vanishes there, the same test gives ~0.8: the
    # metric does see the interpolation of a coarse curve where the spread is small
    rng = np.random.default_rng(3)
    amp = 1 + 0.1 * rng.standard_normal(6)
    f = lambda e: e + 5 * e ** 2  # noqa: E731
    ref = [(GRID, a * f(GRID)) for a in amp]
    coarse = [(GRID[::20], a * f(GRID[::20])) for a in amp]
    r = m.curve_distance_over_sem(ref, coarse, GRID)
    assert r["total"] < 0.3
    assert m.curve_distance_over_sem(ref, coarse, GRID, eps_lo=0.01)["total"] < 0.05


def test_jamming_transitions_and_within():
    e = np.linspace(0, 0.01, 101)
    p = np.where(e < 0.002, 1e-2, np.where(e < 0.006, 1e-12, 1e-4))
    un, re = m.jamming_transitions(e, p)
    assert un == pytest.approx(0.002) and re == pytest.approx(0.006)
    assert all(math.isnan(v) for v in m.jamming_transitions(e, np.full_like(e, 10.0)))
    assert m.within(1.05, 1.0, 0.03, 0.04) is True and m.within(1.06, 1.0, 0.03, 0.04) is False
    assert m.within(float("nan"), 1.0, 0.1) is None
    assert m.difference_z(1.0, 1.0, 0.0) == 0.0 and m.difference_z(2.0, 1.0, 0.5) == pytest.approx(2.0)


def test_divergence_strain():
    x = np.linspace(0, 0.01, 101)
    y = 3 * x
    yv = y.copy()
    yv[60:] += 1e-3  # the variant reaches another minimum from eps = 0.006 on
    assert m.divergence_strain((x, y), (x[::5], yv[::5])) == pytest.approx(0.006)
    assert math.isnan(m.divergence_strain((x, y), (x[::10], y[::10] * (1 + 1e-9))))
