"""Comparison functions of the AQS fidelity atlas (`bench_aqs_fidelity.py`), kept apart so that
the metric itself is tested (tests/test_aqs_fidelity.py) on synthetic curves.

Conventions: a curve is a (strain, y) pair of 1D arrays, strain increasing (non-uniform allowed:
the adaptive step controller stores the strains it visited). y is the paper's shear stress
sigma = -pxy or the pressure P.
"""
from __future__ import annotations

import math
from typing import Optional, Sequence

import numpy as np

from granshear.analysis.curves import jamming_transitions  # noqa: F401 (moved there; used by the report)

__all__ = ["on_grid", "ensemble_on_grid", "curve_distance_over_sem", "window_edges", "first_below",
           "jamming_transitions", "within", "difference_z", "divergence_strain"]

#: default strain windows of the curve metric (clipped to the compared range)
WINDOWS = (0.0, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.15, 0.2, 0.3)


def on_grid(strain, y, grid) -> np.ndarray:
    """``y(strain)`` linearly interpolated onto ``grid`` (NaN outside the curve's strain range).

    NOTE: linear interpolation between visited strains: a stress drop between two visited
    strains becomes a ramp over that interval, so a coarse curve on a fine grid is smeared by at
    most one of its own steps (that smearing is part of what the atlas measures)."""
    x = np.asarray(strain, float)
    y = np.asarray(y, float)
    g = np.asarray(grid, float)
    if x.ndim != 1 or x.shape != y.shape or x.size < 2:
        raise ValueError(f"strain and y must be 1D arrays of equal length >= 2, got {x.shape} and {y.shape}")
    if np.any(np.diff(x) <= 0):
        raise ValueError("strain must be strictly increasing")
    out = np.full(g.shape, np.nan)
    inside = (g >= x[0] - 1e-12) & (g <= x[-1] + 1e-12)
    out[inside] = np.interp(g[inside], x, y)
    return out


def ensemble_on_grid(curves: Sequence, grid) -> np.ndarray:
    """(n_curves, n_grid) array of the curves on ``grid`` (`on_grid`)."""
    return np.vstack([on_grid(x, y, grid) for x, y in curves])


def _mean_sem(Y):
    n = np.sum(np.isfinite(Y), axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        m = np.nanmean(Y, axis=0)
        s = np.nanstd(Y, axis=0, ddof=1) / np.sqrt(n)
    return m, s


def window_edges(lo: float, hi: float, windows=WINDOWS) -> list:
    """Window edges inside [lo, hi] (``windows`` clipped, lo and hi added)."""
    e = [lo] + [w for w in windows if lo < w < hi] + [hi]
    return e


def curve_distance_over_sem(ref_curves: Sequence, var_curves: Sequence, grid, windows=WINDOWS,
                            eps_lo: float = 0.0, eps_hi: Optional[float] = None) -> dict:
    r"""Distance of the variant's averaged curve from the reference's, in standard errors.

    Both ensembles are put on the reference ``grid`` (`on_grid`), averaged over samples, and at
    every grid point z(eps) = (ybar_var - ybar_ref) / sqrt(sem_ref^2 + sem_var^2) (SEM = std over
    samples / sqrt(n)). The distance of a window is the root mean square of z over its grid
    points; ``total`` is the same over [eps_lo, eps_hi].

    Reading: 0 for the same curves, ~1 when the variant is statistically indistinguishable from
    the reference (e.g. an independent draw of the same ensemble: after the first plastic event
    the same state sheared by two variants follows different paths), >> 1 for a bias larger
    than the statistical error. NOTE: the SEMs are added in quadrature as if the ensembles were
    independent; on the same states they are positively correlated, so this is the lenient
    side -- a variant with D <= 1 has a bias no larger than the error bar of either curve.
    Grid points where both SEMs vanish (every curve equal: e.g. the zero strain, or unjammed
    stretches with sigma = 0 in all samples) count as z = 0 if the means agree (to 1e-14 of the
    largest |mean|); otherwise they are left out and counted in ``n_degenerate``.
    """
    g = np.asarray(grid, float)
    hi = g[-1] if eps_hi is None else float(eps_hi)
    sel = (g >= eps_lo - 1e-12) & (g <= hi + 1e-12)
    g = g[sel]
    R = ensemble_on_grid(ref_curves, g)
    V = ensemble_on_grid(var_curves, g)
    ok = np.all(np.isfinite(R), axis=0) & np.all(np.isfinite(V), axis=0)
    mr, sr = _mean_sem(R)
    mv, sv = _mean_sem(V)
    se = np.sqrt(sr ** 2 + sv ** 2)
    diff = mv - mr
    scale = np.nanmax(np.abs(mr[ok])) if ok.any() else 1.0
    degenerate = ok & ~(se > 1e-14 * max(scale, 1e-300))
    z = np.full(g.shape, np.nan)
    good = ok & ~degenerate
    z[good] = diff[good] / se[good]
    same = degenerate & (np.abs(diff) <= 1e-14 * max(scale, 1e-300))
    z[same] = 0.0
    use = np.isfinite(z)

    def rms(m):
        return float(math.sqrt(np.mean(z[m] ** 2))) if m.any() else math.nan

    edges = window_edges(float(g[0]), float(g[-1]), windows)
    wins = []
    for a, b in zip(edges[:-1], edges[1:]):
        m = use & (g >= a - 1e-12) & (g <= b + 1e-12)
        wins.append(dict(lo=a, hi=b, distance=rms(m), points=int(m.sum()),
                         mean_diff=float(np.mean(diff[m])) if m.any() else math.nan,
                         mean_sem_ref=float(np.mean(sr[m])) if m.any() else math.nan))
    ref_rms = float(np.sqrt(np.mean(mr[ok] ** 2))) if ok.any() else math.nan
    rel = float(np.sqrt(np.mean(diff[ok] ** 2)) / ref_rms) if ok.any() and ref_rms > 0 else math.nan
    return dict(total=rms(use), windows=wins, n_points=int(use.sum()), n_degenerate=int((degenerate & ~same).sum()),
                rel_diff=rel, grid=g, z=z, mean_ref=mr, mean_var=mv, sem_ref=sr, sem_var=sv)


def divergence_strain(ref, var, rtol: float = 1e-6) -> float:
    """First strain visited by both curves ((strain, y) pairs of one sample) where they differ by
    more than ``rtol`` x max|y_ref| (the two protocols have reached different minima from there
    on); NaN if they agree at every shared strain."""
    xr, yr = (np.asarray(a, float) for a in ref)
    xv, yv = (np.asarray(a, float) for a in var)
    k = np.clip(np.searchsorted(xr, xv), 0, xr.size - 1)
    k = np.where((k > 0) & (np.abs(xr[k - 1] - xv) < np.abs(xr[k] - xv)), k - 1, k)
    shared = np.abs(xr[k] - xv) < 1e-9
    scale = np.max(np.abs(yr)) if yr.size else 0.0
    bad = shared & (np.abs(yv - yr[k]) > rtol * scale)
    return float(xv[np.flatnonzero(bad)[0]]) if bad.any() else math.nan


def first_below(strain, y, threshold: float, start: int = 1) -> float:
    """First strain (index >= start) where y < threshold; NaN if none."""
    y = np.asarray(y, float)
    k = np.flatnonzero(y[start:] < threshold)
    return float(np.asarray(strain, float)[start + k[0]]) if k.size else math.nan


def within(x_var: float, x_ref: float, err_ref: float, err_var: float = 0.0) -> Optional[bool]:
    """Is |x_var - x_ref| <= sqrt(err_ref^2 + err_var^2)? None where a value or error is undefined."""
    vals = (x_var, x_ref, err_ref, err_var)
    if not all(isinstance(v, (int, float, np.floating)) and math.isfinite(v) for v in vals):
        return None
    return bool(abs(x_var - x_ref) <= math.hypot(err_ref, err_var) * (1 + 1e-12))


def difference_z(x_var, x_ref, err_ref, err_var=0.0) -> float:
    """(x_var - x_ref) / sqrt(err_ref^2 + err_var^2); NaN where undefined, 0 for equal values."""
    try:
        d = float(x_var) - float(x_ref)
        e = math.hypot(float(err_ref), float(err_var))
    except (TypeError, ValueError):
        return math.nan
    if not math.isfinite(d) or not math.isfinite(e):
        return math.nan
    if e == 0:
        return 0.0 if d == 0 else math.inf
    return d / e
