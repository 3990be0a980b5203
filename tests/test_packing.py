"""Packing, size distributions, ASE / LAMMPS-data round trips, overlap check."""
import math

import numpy as np
import pytest
from scipy import stats

from granshear.packing import (BidisperseDiameters, Packing, PowerLawDiameters, bin_diameters, default_distribution,
                               overlaps, random_packing, require_no_overlaps, sphere_volume)


def test_phi_and_volume(dim):
    p = random_packing(50, dim, 0.4, seed=1)
    assert p.d == dim and p.positions.shape == (50, dim)
    assert p.phi == pytest.approx(0.4, rel=1e-12)
    assert p.volume == pytest.approx(np.prod(p.box))
    # tilt changes neither volume nor phi
    q = p.copy(tilt=[0.3 * p.box[1], 0, 0])
    assert q.phi == pytest.approx(p.phi, rel=1e-14) and q.strain == pytest.approx(0.3)
    assert p.scaled_to_phi(0.5).phi == pytest.approx(0.5, rel=1e-12)


def test_seeded_reproducible():
    a, b, c = random_packing(40, 3, 0.3, seed=7), random_packing(40, 3, 0.3, seed=7), random_packing(40, 3, 0.3, seed=8)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.diameters, b.diameters)
    assert not np.array_equal(a.positions, c.positions)


@pytest.mark.parametrize("power,d", [(3.0, 3), (2.0, 2)])
def test_power_law_distribution_continuous(power, d):
    dist = PowerLawDiameters(power=power, ratio=0.45, n_species=None)
    rng = np.random.default_rng(0)
    x = dist.sample(200_000, rng)
    assert x.min() >= dist.d_min and x.max() <= dist.d_max
    assert dist.d_min / dist.d_max == pytest.approx(0.45)
    assert x.mean() == pytest.approx(1.0, abs=3 * x.std() / math.sqrt(x.size))
    # analytic CDF of P(D) ~ D^-power on [Dmin, Dmax]: KS test (false-alarm rate 1e-3)
    a, b = dist.d_min ** (1 - power), dist.d_max ** (1 - power)
    cdf = lambda t: (a - np.asarray(t) ** (1 - power)) / (a - b)  # noqa: E731
    assert stats.kstest(x[:20000], cdf).pvalue > 1e-3
    # and the mean of the analytic distribution is exactly 1
    grid = np.linspace(dist.d_min, dist.d_max, 200001)
    pdf = grid ** -power
    assert np.trapezoid(grid * pdf, grid) / np.trapezoid(pdf, grid) == pytest.approx(1.0, rel=1e-8)


def test_species_mixture_is_exact_quantile_binning():
    dist = PowerLawDiameters(power=3.0, ratio=0.45, n_species=16)
    sp = dist.species()
    assert sp.size == 16 and np.all(np.diff(sp) > 0)
    assert sp.mean() == pytest.approx(1.0, rel=1e-12)  # equal-probability bins: mean of bin means = 1
    x = dist.sample(160, np.random.default_rng(1))
    assert set(np.round(x, 12)) == set(np.round(sp, 12))
    assert np.all(np.bincount(np.searchsorted(sp, x - 1e-12)) == 10)


def test_bidisperse():
    dist = BidisperseDiameters(1.4)
    x = dist.sample(100, np.random.default_rng(0))
    assert x.mean() == pytest.approx(1.0) and x.max() / x.min() == pytest.approx(1.4)


def test_default_distribution_by_dimension():
    assert default_distribution(3).power == 3 and default_distribution(2).power == 2


@pytest.mark.parametrize("kw,match", [
    (dict(phi=-0.1), "phi"), (dict(phi=1.2), "phi"), (dict(d=4), "d"), (dict(n=1), "n"), (dict(seed=-1), "seed")])
def test_random_packing_bad_input(kw, match):
    args = dict(n=10, d=3, phi=0.3, seed=0)
    args.update(kw)
    with pytest.raises(ValueError, match=match):
        random_packing(**args)


@pytest.mark.parametrize("field,value,match", [
    ("diameters", np.r_[np.ones(9), 0.0], "diameters"), ("diameters", -np.ones(10), "diameters"),
    ("box", [1, 1], "box"), ("box", [1, -1, 1], "box"), ("positions", np.ones((10, 4)), "d"),
    ("tilt", [0, 0.1, 0], None)])
def test_packing_validation(field, value, match):
    kw = dict(positions=np.zeros((10, 3)), diameters=np.ones(10), box=[3, 3, 3])
    if field == "tilt":  # xz tilt forbidden in 2D
        kw = dict(positions=np.zeros((10, 2)), diameters=np.ones(10), box=[3, 3], tilt=value)
        with pytest.raises(ValueError, match="2"):
            Packing(**kw)
        return
    kw[field] = value
    with pytest.raises(ValueError, match=match):
        Packing(**kw)


def test_overlaps_matches_brute_force(dim):
    p = random_packing(60, dim, 0.5, seed=3)
    p = p.copy(tilt=[0.37 * p.box[1]] + ([0.1, -0.2] if dim == 3 else [0, 0]))
    o = overlaps(p)
    # brute force over explicit images
    n = 0
    for i in range(p.n):
        for j in range(i + 1, p.n):
            dr = p.minimum_image(p.positions[i] - p.positions[j])
            n += np.linalg.norm(dr) < 0.5 * (p.diameters[i] + p.diameters[j])
    assert len(o) == n > 0


def test_ase_roundtrip(tmp_path, dim):
    p = random_packing(30, dim, 0.3, seed=4)
    p = p.copy(tilt=[0.2, 0.0, 0.0])
    f = tmp_path / "p.xyz"
    p.write(f)
    text = f.read_text()
    assert "radius" in text and "Lattice" in text  # OVITO reads radius + cell from extended XYZ
    q = Packing.read(f)
    assert q.d == dim
    assert np.allclose(q.positions, p.positions) and np.allclose(q.diameters, p.diameters)
    assert np.allclose(q.box, p.box) and np.allclose(q.tilt, p.tilt)


def test_lammps_data_roundtrip(tmp_path, dim):
    p = random_packing(30, dim, 0.3, seed=5)
    p = p.copy(tilt=[0.25, 0.0, 0.0])
    f = tmp_path / "p.data"
    p.write(f)
    q = Packing.read(f)
    assert q.d == dim and np.allclose(q.diameters, p.diameters)
    assert np.allclose(q.box, p.box) and np.allclose(q.tilt, p.tilt)
    # positions come back wrapped into the cell: equal modulo lattice vectors
    dr = p.minimum_image(q.positions - p.positions)
    assert np.abs(dr).max() < 1e-12


def test_sphere_volume():
    assert sphere_volume(2.0, 3) == pytest.approx(4 * math.pi / 3)
    assert sphere_volume(2.0, 2) == pytest.approx(math.pi)


def test_require_no_overlaps():
    p = random_packing(50, 3, 0.3, seed=0)
    with pytest.raises(ValueError, match="overlapping hard-particle"):
        require_no_overlaps(p, "start state")
    lattice = Packing(positions=np.array([[0.5, 0.5, 0.5], [2.0, 0.5, 0.5]]), diameters=[1.0, 1.0], box=[3, 3, 3])
    assert require_no_overlaps(lattice) is lattice


def test_bin_diameters_keeps_mean_and_makes_m_species():
    p = random_packing(100, 3, 0.3, seed=1, distribution=PowerLawDiameters(n_species=None))
    b = bin_diameters(p, 10)
    assert np.unique(b.diameters).size == 10
    assert b.diameters.mean() == pytest.approx(p.diameters.mean(), rel=1e-12)
    assert abs(b.phi - p.phi) / p.phi < 0.02


def _sheared(d, seed=3):
    p = random_packing(200, d, 0.6, seed=seed)
    tilt = np.array([0.23 * p.box[1], 0.0, 0.0]) if d == 2 else np.array([0.23 * p.box[1], 0.11, -0.07])
    pos = p.positions.copy()
    pos[::7] += 0.9 * p.box[0]   # (some outside the cell)
    pos[::11] -= 1.3 * p.box[1]
    return Packing(positions=pos, diameters=p.diameters, box=p.box, tilt=tilt, d=d)


@pytest.mark.parametrize("d", [2, 3])
def test_wrapping_is_exact_and_elementwise(d):
    """`Packing.wrapped` shifts by whole cell vectors only: positions already inside the cell are
    kept bit for bit (np.linalg.solve / `@` round trips changed ~10-40 % of them in the last bit),
    every position ends inside, and each shift is an integer combination of the cell vectors;
    `to_fractional` agrees with a linear solve to round-off; a non-triangular cell is refused."""
    from granshear.packing import to_cartesian, to_fractional

    p = _sheared(d)
    s = p.fractional()
    np.testing.assert_allclose(s, np.linalg.solve(p.cell.T, p.positions.T).T, rtol=0, atol=1e-13)
    np.testing.assert_allclose(to_cartesian(s, p.cell), p.positions, rtol=0, atol=1e-12)
    inside = np.all((s >= 0) & (s < 1), axis=1)
    assert 0 < inside.sum() < p.n
    w = p.wrapped()
    assert np.array_equal(w.positions[inside], p.positions[inside])
    sw = w.fractional()
    assert np.all(sw >= -1e-12) and np.all(sw < 1 + 1e-12)
    shift = to_fractional(p.positions - w.positions, p.cell)
    np.testing.assert_allclose(shift, np.round(shift), rtol=0, atol=1e-9)
    dr = p.minimum_image(p.positions[:50] - p.positions[50:100])
    sd = to_fractional(dr, p.cell)
    assert np.all(np.abs(sd) <= 0.5 + 1e-12)
    bad = np.eye(d)
    bad[0, 1] = 0.1
    with pytest.raises(ValueError, match="lower-triangular"):
        to_fractional(p.positions, bad)


_KERNEL_CHILD = r"""
import sys, numpy as np
from granshear.packing import Packing
from granshear.contacts import coordination
z = np.load(sys.argv[1])
p = Packing(positions=z["positions"], diameters=z["diameters"], box=z["box"], tilt=z["tilt"], d=3)
np.save(sys.argv[2], np.concatenate([p.wrapped().positions.ravel(), [coordination(p)["z"]]]))
"""


@pytest.mark.skipif(__import__("platform").machine() not in ("x86_64", "AMD64"), reason="OpenBLAS x86 kernels")
def test_wrapping_and_contacts_are_the_same_under_every_blas_kernel(tmp_path):
    """The LAMMPS input of a reopened or resumed run (`wrapped`) and the contact numbers do not
    depend on the BLAS kernel the CPU picks: the machine's own and OpenBLAS' pre-FMA Prescott
    kernel give the same bits (before, 96 of 1000 wrapped positions of a sheared packing differed
    between kernels with and without FMA)."""
    import os
    import subprocess
    import sys

    p = _sheared(3)
    np.savez(tmp_path / "p.npz", positions=p.positions, diameters=p.diameters, box=p.box, tilt=p.tilt)
    out = {}
    for core in ("", "Prescott"):
        env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_CORETYPE"}
        if core:
            env["OPENBLAS_CORETYPE"] = core
        f = tmp_path / f"w{core}.npy"
        r = subprocess.run([sys.executable, "-c", _KERNEL_CHILD, str(tmp_path / "p.npz"), str(f)], env=env,
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr[-2000:]
        out[core] = np.load(f)
    assert np.array_equal(out[""], out["Prescott"])
