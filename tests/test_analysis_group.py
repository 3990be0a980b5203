"""granshear.analysis.group (the per-group analysis of fig3, s14, s16): synthetic ensembles of
curves with a known exponent and a known yield point, with sample-to-sample scatter that is
correlated along the strain (as plastic events make it in a real ensemble)."""
import numpy as np
import pytest
from scipy.optimize import brentq

from granshear.analysis import GroupAnalysis, NotComputedError, analyse_group, average_curves

EPS = np.arange(1, 301) * 1e-3


def power_then_drop(eps, nu=2.0, a=1.0, ep=0.2):
    """a eps^nu up to ep, then a linear drop: the fit window sigma < 0.9 sigma_max is a pure power law."""
    return np.where(eps <= ep, a * eps**nu, a * ep**nu * (1 - 3 * (eps - ep)))


def smooth_peak(e, a=10.0, nu=2.0, b=0.15, p=4):
    """a eps^nu exp(-(eps/b)^p): peak at b (nu/p)^(1/p)."""
    return a * e**nu * np.exp(-(e / b) ** p)


E_MAX = 0.15 * (2.0 / 4) ** 0.25
S_MAX = smooth_peak(E_MAX)
EPS_Y = brentq(lambda e: smooth_peak(e) - 0.98 * S_MAX, 1e-3, E_MAX, xtol=1e-14)


def ensemble(rng, n, curve=power_then_drop, s=0.03, modes=3, noise=0.0):
    """n samples sigma_k = curve(eps) exp(delta_k(eps)), delta_k a random smooth function of log eps
    (``modes`` Fourier modes, amplitude ``s``, stationary variance): the expected curve is
    exp(modes s^2) curve(eps), so it has the exponent and the yield strain of ``curve``; the
    deviations of one sample are correlated along the strain. ``noise``: additive white noise."""
    u = np.log(EPS)
    w = np.arange(1, modes + 1)[:, None] * 2 * np.pi / (u[-1] - u[0])
    out = []
    for _ in range(n):
        a, b = rng.normal(size=(2, modes, 1))
        d = s * np.sum(a * np.cos(w * u) + b * np.sin(w * u), axis=0)
        out.append((EPS, curve(EPS) * np.exp(d) + noise * rng.normal(size=EPS.size)))
    return out


@pytest.mark.parametrize("error", ["bootstrap", "jackknife"])
def test_nu_recovered_within_its_error_at_stated_rate(error):
    """60 ensembles of 8 curves, nu = 2: nu within 1 nu_err in 67 % and within 2 nu_err in 92 %
    (measured, bootstrap and jackknife alike); the fit's own OLS error of the average curve covers
    only 7 % / 15 %: it treats the correlated deviations as independent points (why the
    errors are resampled over samples)."""
    rng = np.random.default_rng(1)
    z, z_fit = [], []
    for _ in range(60):
        g = analyse_group(ensemble(rng, 8), error=error, n_resample=100)
        assert g.error_method == error and g.n_resample_ok["nu"] == (100 if error == "bootstrap" else 8)
        z.append(abs(g.nu - 2.0) / g.nu_err)
        z_fit.append(abs(g.nu - 2.0) / g.nu_fit_err)
    z, z_fit = np.array(z), np.array(z_fit)
    assert 0.5 <= np.mean(z < 1) <= 0.85
    assert np.mean(z < 2) >= 0.85
    assert np.mean(z_fit < 1) < 0.2  # the single-fit error is far too small for an ensemble


def test_error_shrinks_as_one_over_sqrt_n():
    """Mean bootstrap nu_err over 10 ensembles each of n = 4, 16, 64 curves: ratios 2.4 and 2.05
    (measured) for a factor 4 in n, i.e. ~ 1/sqrt(n)."""
    rng = np.random.default_rng(2)
    err = {n: np.mean([analyse_group(ensemble(rng, n), n_resample=100).nu_err for _ in range(10)])
           for n in (4, 16, 64)}
    assert err[4] / err[16] == pytest.approx(2.0, rel=0.25)
    assert err[16] / err[64] == pytest.approx(2.0, rel=0.25)


def test_yield_point_of_known_maximum():
    """Identical noise-free curves: eps_Y, sigma_Y of the known peak exactly, zero error over
    samples, the exponent of the window; then 40 ensembles of 8 curves with correlated scatter:
    eps_Y within 1 / 2 errors in 60 % / 92 % (measured), no systematic shift beyond its error."""
    g = analyse_group([(EPS, smooth_peak(EPS))] * 5)
    assert g.yield_method == "fit" and g.error_method == "bootstrap"
    assert g.eps_Y == pytest.approx(EPS_Y, abs=1e-8)
    assert g.sigma_Y == pytest.approx(0.98 * S_MAX, rel=1e-9)
    assert g.eps_Y_err == pytest.approx(0.0, abs=1e-12) and g.sigma_Y_err == pytest.approx(0.0, abs=1e-12)
    assert g.yield_fit.eps_max == pytest.approx(E_MAX, abs=1e-7)
    rng = np.random.default_rng(3)
    d, e = [], []
    for _ in range(40):
        g = analyse_group(ensemble(rng, 8, curve=smooth_peak), n_resample=100)
        assert g.n_resample_ok["eps_Y"] == 100
        d.append(g.eps_Y - EPS_Y)
        e.append(g.eps_Y_err)
    d, e = np.array(d), np.array(e)
    assert 0.45 <= np.mean(np.abs(d) < e) <= 0.9
    assert np.mean(np.abs(d) < 2 * e) >= 0.85
    assert abs(d.mean()) < 3 * d.std() / np.sqrt(d.size)
    assert np.std(d) == pytest.approx(np.mean(e), rel=0.35)  # the error is the real scatter


def test_breaking_points_and_fallback_and_few_samples():
    """eps_b is the mean +- SEM of the strains before each curve's largest drop; a curve whose
    peak fit fails gives NaN eps_Y with the message, or the raw maximum with yield_fallback;
    fewer than 3 curves: the fits' own errors (error_method 'fit')."""
    curves = []
    for k, ep in enumerate((0.15, 0.17, 0.2, 0.22)):
        s = power_then_drop(EPS, ep=ep)
        j = int(np.searchsorted(EPS, ep + 0.03))
        s[j + 1:] -= 0.02 * (1 + k)  # largest drop right after EPS[j]
        curves.append((EPS, s))
    g = analyse_group(curves)
    jb = [EPS[int(np.searchsorted(EPS, ep + 0.03))] for ep in (0.15, 0.17, 0.2, 0.22)]
    assert g.eps_b == pytest.approx(np.mean(jb), abs=1e-12)
    assert g.eps_b_err == pytest.approx(np.std(jb, ddof=1) / 2, rel=1e-9)
    # a coarse, noisy curve: the polynomial peak fit fails ("too few points")
    coarse = EPS[::25]
    rng = np.random.default_rng(4)
    noisy = [(coarse, smooth_peak(coarse) + rng.normal(0, 0.01, coarse.size)) for _ in range(4)]
    g = analyse_group(noisy)
    assert np.isnan(g.eps_Y) and np.isnan(g.eps_Y_err) and g.yield_method == "none"
    assert "too few points" in g.messages["yield"] and "too few points" in g.as_dict()["yield_message"]
    r = analyse_group(noisy, yield_fallback="raw_max")
    avg = average_curves(noisy)
    k = int(np.argmax(avg.mean))
    assert r.yield_method == "raw max" and r.eps_Y == avg.strain[k] and r.sigma_Y == avg.mean[k]
    assert np.isfinite(r.eps_Y_err) and 0 <= r.eps_Y_err < 0.05
    two = analyse_group(ensemble(np.random.default_rng(5), 2, curve=smooth_peak))
    assert two.error_method == "fit" and two.nu_err == two.fit.nu_err
    assert two.eps_Y_err == two.yield_fit.eps_Y_err > 0  # residual bootstrap of the polynomial


def test_bad_parameters_and_not_computed():
    with pytest.raises(ValueError, match="error must be"):
        GroupAnalysis(error="sem")
    with pytest.raises(ValueError, match="yield_fallback"):
        GroupAnalysis(yield_fallback="max")
    with pytest.raises(ValueError, match="x "):
        GroupAnalysis(x=1.5)
    with pytest.raises(ValueError, match="curves"):
        GroupAnalysis().compute([])
    with pytest.raises(NotComputedError):
        GroupAnalysis().nu
    d = analyse_group(ensemble(np.random.default_rng(6), 3)).as_dict()
    assert {"n_samples", "nu", "nu_err", "eps_Y", "eps_Y_err", "sigma_Y", "sigma_Y_err", "eps_b", "eps_b_err",
            "strain", "stress", "sem", "fit", "yield_method", "error_method"} <= set(d)
    assert d["n_samples"] == 3 and d["stress"].shape == EPS.shape


def _peak_then_plateau(e, top=2.0, ep=0.1, drop=0.05):
    """Linear rise to ``top`` at ``ep``, linear fall to 1 over ``drop``, then flat at 1."""
    return np.where(e <= ep, top * e / ep, np.where(e <= ep + drop, top - (top - 1) * (e - ep) / drop, 1.0))


def test_stress_overshoot_of_known_curves_and_its_limits():
    """A peak of height 2 over a plateau at 1, both flanks of slope 20: a centred window w at the
    tip averages 2 - 5 w (1.995 for w = 1e-3, 1.95 for the default 0.01), whatever the stress
    unit and the grid; a rising plateau 1 - exp(-eps/0.02) gives 1 (no overshoot); bad windows
    and a zero late stress are refused by name."""
    from granshear.analysis import stress_overshoot

    e = np.arange(0, 2501) * 1e-4
    s = _peak_then_plateau(e)
    assert stress_overshoot(e, s, smooth=1e-3) == pytest.approx(2 - 5e-3, rel=1e-3)
    assert stress_overshoot(e, 7.5 * s, smooth=1e-3) == pytest.approx(stress_overshoot(e, s, smooth=1e-3), rel=1e-12)
    assert stress_overshoot(e, s) == pytest.approx(2 - 5e-2, rel=1e-3)
    coarse = e[::20]
    assert stress_overshoot(coarse, _peak_then_plateau(coarse)) == pytest.approx(2 - 5e-2, rel=1e-2)
    plateau = 1 - np.exp(-e / 0.02)
    assert stress_overshoot(e, plateau) == pytest.approx(1.0, abs=2e-3)
    for kw, text in ((dict(smooth=0.0), "smooth must be a strain in"), (dict(tail=0.3), "tail must be a strain in"),
                     (dict(smooth=float("nan")), "smooth")):
        with pytest.raises(ValueError, match=text):
            stress_overshoot(e, s, **kw)
    with pytest.raises(ValueError, match="late stress .* must be > 0"):
        stress_overshoot(e, np.where(e < 0.2, s, 0.0))


def test_group_overshoot_is_the_average_curves_with_resampled_errors():
    """GroupAnalysis.overshoot: identical curves give the single curve's value with zero error; an
    ensemble with correlated scatter gets a finite bootstrap error that covers the expected curve's
    value; below min_samples no error; a bad window is refused at construction."""
    from granshear.analysis import stress_overshoot

    e = np.arange(1, 2501) * 1e-4
    s = _peak_then_plateau(e)
    d = analyse_group([(e, s)] * 4).as_dict()
    assert d["overshoot"] == pytest.approx(stress_overshoot(e, s)) and d["overshoot_err"] == pytest.approx(0, abs=1e-12)
    rng = np.random.default_rng(4)
    curves = [(e, s * (1 + 0.1 * rng.normal()) + 0.05 * np.sin(40 * e + rng.uniform(0, 6))) for _ in range(8)]
    d = analyse_group(curves).as_dict()
    assert 0 < d["overshoot_err"] < 0.2 and abs(d["overshoot"] - stress_overshoot(e, s)) < 3 * d["overshoot_err"]
    assert np.isnan(analyse_group(curves[:2]).as_dict()["overshoot_err"])
    with pytest.raises(ValueError, match="overshoot_tail must be a strain > 0"):
        GroupAnalysis(overshoot_tail=0.0)
