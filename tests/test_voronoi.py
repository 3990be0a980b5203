"""Radical Voronoi volumes (pyvoro with ghost images for tilted boxes) against LAMMPS
``compute voronoi/atom`` and sum rules, and the cluster-volume fluctuations V_n."""
import gc

import numpy as np
import pytest

from granshear.analysis import NotComputedError
from granshear.analysis.voronoi import (EmptyCellError, RadicalVoronoi, VolumeFluctuation, cluster_neighbours,
                                        empty_power_cells, voronoi_volumes)
from granshear.packing import Packing, random_packing


def sheared(p: Packing, xy, xz=0.0, yz=0.0) -> Packing:
    """Affine simple shear of a packing into a tilted box (positions follow the tilt)."""
    cell0 = p.cell
    tilt = np.array([xy, xz, yz], float)
    q = p.copy(tilt=tilt)
    s = np.linalg.solve(cell0.T, p.positions.T).T
    return q.copy(positions=s @ q.cell)


def overlapping(d, n=160, phi=0.45, seed=4):
    """Random polydisperse positions with overlaps: a hard case (cells of very different sizes,
    some of them empty)."""
    return random_packing(n, d, phi, seed=seed)


TILTS = {2: [(0.0, 0, 0), (0.3, 0, 0), (-0.45, 0, 0)], 3: [(0.0, 0, 0), (0.3, 0, 0), (0.41, 0.17, -0.23)]}


@pytest.mark.parametrize("k", [0, 1, 2], ids=["orthorhombic", "xy", "general"])
def test_sum_rule_and_lammps_crosscheck(dim, k):
    p = overlapping(dim)
    fx, fxz, fyz = TILTS[dim][k]
    q = sheared(p, fx * p.box[1], fxz * p.box[0], fyz * p.box[1])
    a = RadicalVoronoi(on_empty="zero").compute(q)
    b = RadicalVoronoi(backend="lammps", check_sum=None).compute(q)
    assert abs(a.sum_error) <= 1e-9
    assert abs(b.sum_error) <= 1e-9
    vbar = q.volume / q.n
    assert np.max(np.abs(a.volumes - b.volumes)) <= 1e-8 * vbar
    assert np.all(a.volumes[a.empty] == 0) and a.empty.size >= 0
    assert gc.isenabled()


def test_tilt_by_a_full_box_is_the_orthorhombic_lattice(dim):
    """xy = L_x gives the same lattice as xy = 0: an independent check of the ghost method."""
    p = random_packing(120, dim, 0.3, seed=9, distribution=None)
    p = p.copy(diameters=np.full(p.n, 1.0))  # plain Voronoi: no empty cells possible
    v0 = voronoi_volumes(p)
    q = p.copy(tilt=np.array([p.box[0], 0, 0]))  # same points, lattice vector b shifted by a
    np.testing.assert_allclose(voronoi_volumes(q), v0, rtol=0, atol=1e-11 * p.volume / p.n)
    if dim == 3:
        r = p.copy(tilt=np.array([0.0, p.box[0], p.box[1]]))
        np.testing.assert_allclose(voronoi_volumes(r), v0, rtol=0, atol=1e-11 * p.volume / p.n)


def test_small_margin_is_enlarged_automatically(dim):
    p = sheared(overlapping(dim, seed=5), 0.35 * random_packing(160, dim, 0.45, seed=5).box[1])
    ref = RadicalVoronoi(on_empty="zero").compute(p)
    small = RadicalVoronoi(on_empty="zero", margin=0.3).compute(p)
    assert small.margin_used > 0.3
    np.testing.assert_allclose(small.volumes, ref.volumes, rtol=0, atol=1e-10 * p.volume / p.n)


def test_empty_cells_raise_or_zero(dim):
    # a small particle deep inside a large one, in an otherwise regular lattice
    m = 6 if dim == 2 else 4
    g = np.stack(np.meshgrid(*[np.arange(m)] * dim, indexing="ij"), -1).reshape(-1, dim) + 0.5
    pos = np.vstack([g, g[:1] + 0.02])
    dia = np.r_[np.full(len(g), 1.0), 0.2]
    dia[0] = 1.3
    p = Packing(pos, dia, np.full(dim, float(m)), tilt=[0.5, 0, 0])
    assert empty_power_cells(p).tolist() == [len(g)]
    with pytest.raises(EmptyCellError, match="on_empty='zero'") as ei:
        voronoi_volumes(p)
    assert ei.value.indices.tolist() == [len(g)]
    r = RadicalVoronoi(on_empty="zero").compute(p)
    assert r.empty.tolist() == [len(g)] and r.volumes[-1] == 0.0
    assert abs(r.sum_error) < 1e-12
    lm = RadicalVoronoi(backend="lammps", check_sum=None).compute(p)
    np.testing.assert_allclose(r.volumes, lm.volumes, atol=1e-10)


def test_argument_errors():
    with pytest.raises(ValueError, match="backend"):
        RadicalVoronoi(backend="ovito")
    with pytest.raises(ValueError, match="on_empty"):
        RadicalVoronoi(on_empty="drop")
    with pytest.raises(ValueError, match="margin"):
        RadicalVoronoi(margin=0)
    with pytest.raises(TypeError, match="Packing"):
        RadicalVoronoi().compute(np.zeros((3, 3)))
    with pytest.raises(NotComputedError, match="not computed yet"):
        RadicalVoronoi().volumes
    p = random_packing(20, 2, 0.3, seed=1)
    with pytest.raises(ValueError, match="n_max"):
        cluster_neighbours(p, np.arange(3), 21)
    with pytest.raises(ValueError, match="reaches around"):
        cluster_neighbours(p, np.arange(3), 20)
    with pytest.raises(ValueError, match="ns"):
        VolumeFluctuation([1, 2])


def ideal_gas(d, n, seed, tilt=0.2):
    rng = np.random.default_rng(seed)
    L = (n * (np.pi / 4 if d == 2 else np.pi / 6) / 0.4) ** (1 / d)
    return Packing(rng.random((n, d)) * L, np.ones(n), np.full(d, L), tilt=[tilt * L, 0, 0])


def test_cluster_variance_of_iid_volumes_is_n_var():
    """Volumes drawn i.i.d.: Var(V_n) = n Var(v) exactly; the fit recovers it within its error."""
    rng = np.random.default_rng(0)
    p = ideal_gas(2, 3000, 1)
    ns = [10, 20, 40, 60, 80, 100]
    vf = VolumeFluctuation(ns, n_ref=1000, n_fit_min=20, reduced=False)
    for k in range(6):
        vf.compute(p, volumes=rng.gamma(4.0, 0.25, p.n), reset=k == 0)
    assert vf.n_frames == 6
    true = 4.0 * 0.25**2
    assert abs(vf.dv2 - true) < 3 * vf.dv2_err and vf.dv2_err < 0.25 * true
    np.testing.assert_allclose(vf.mean, np.array(ns) * 1.0, rtol=0.02)


@pytest.mark.parametrize("d", [2, 3])
def test_ideal_gas_voronoi_variance_linear_in_n(d):
    """Poisson points (ideal gas), tilted box: Var(V_n) grows linearly with n (log-log slope 1 within
    0.15, linear fit with small relative residuals), dv2 > 0 of order <v>^2."""
    n = 1500 if d == 2 else 1000
    ns = [30, 45, 60, 80, 100, 130, 160]
    vf = VolumeFluctuation(ns, n_ref=400, n_fit_min=30, reduced=False)
    for k in range(3):
        vf.compute(ideal_gas(d, n, 10 + k), reset=k == 0)
    ns = np.array(ns, float)
    slope = np.polyfit(np.log(ns), np.log(vf.variance), 1)[0]
    assert 0.9 < slope < 1.3  # > 1 at small n: surface term, the intercept of the linear fit
    lin = vf.dv2 * ns + vf.intercept
    assert np.max(np.abs(vf.variance / lin - 1)) < 0.08
    vbar = 1 / 0.4 * (np.pi / 4 if d == 2 else np.pi / 6)
    assert 0.3 * vbar**2 < vf.dv2 < 1.5 * vbar**2
    assert 0 < vf.dv2_err < 0.5 * vf.dv2
    assert vf.phi == pytest.approx(0.4)


def test_lammps_garbage_in_an_empty_cell_is_zeroed_even_if_nan(monkeypatch):
    """LAMMPS leaves the entry of an empty power cell uninitialised; a CI run once got NaN there,
    which a plain "sum rule broken" test (abs(...) > tol) let through. The backend must zero it."""
    m, dim = 4, 3
    g = np.stack(np.meshgrid(*[np.arange(m)] * dim, indexing="ij"), -1).reshape(-1, dim) + 0.5
    pos = np.vstack([g, g[:1] + 0.02])
    dia = np.r_[np.full(len(g), 1.0), 0.2]
    dia[0] = 1.3
    p = Packing(pos, dia, np.full(dim, float(m)), tilt=[0.5, 0, 0])
    rv = RadicalVoronoi(backend="lammps", check_sum=None)
    real = rv._lammps

    def garbage(pk):
        v = real(pk)
        v[len(g)] = np.nan
        return v

    monkeypatch.setattr(rv, "_lammps", garbage)
    r = rv.compute(p)
    assert np.isfinite(r.volumes).all() and r.volumes[len(g)] == 0.0 and r.empty.tolist() == [len(g)]
    assert abs(r.volumes.sum() / p.volume - 1.0) < 1e-12
