"""Swap Monte Carlo: validity (independent overlap check), exactness (numpy reference, skin
independence, resume bit for bit), detailed-balance sanity, equations of state, diagnostics."""
import numpy as np
import pytest
from scipy import stats

from granshear.packing import BidisperseDiameters, Packing, overlaps, random_packing
from granshear.swapmc import MCState, equilibrate, grow
from granshear.swapmc import pressure as P
from granshear.swapmc.diagnostics import tau_alpha
from granshear.swapmc.reference import XoshiroPy, run_moves_numpy

MONO = BidisperseDiameters(size_ratio=1.0)


@pytest.mark.parametrize("d,phi,n", [(3, 0.58, 200), (2, 0.78, 200)])
def test_grow_exact_phi_zero_overlaps_exact_diameters(d, phi, n):
    p = grow(n, d, phi, seed=3)
    assert abs(p.phi - phi) < 1e-12
    assert len(overlaps(p)) == 0
    ref = random_packing(n, d, 0.1, seed=3)  # same seed: the same sampled multiset
    np.testing.assert_array_equal(np.sort(p.diameters), np.sort(ref.diameters))


@pytest.mark.parametrize("d,window", [(2, None), (3, None), (3, 0.25)])
def test_kernel_equals_numpy_reference_move_for_move(d, window):
    p = grow(64, d, 0.45 if d == 3 else 0.65, seed=1)
    st = MCState.from_packing(p, seed=11)
    xd_ref = st.xd.copy()
    rng = XoshiroPy(st.rng)
    c_ref = np.zeros(5, np.int64)
    for _ in range(3):  # several calls: the restricted chain must not depend on call boundaries
        st.run(1000, 0.08, 0.3, swap_window=window)
    run_moves_numpy(xd_ref, st.box, d, rng, 3000, 0.08, 0.3, c_ref, swap_window=window)
    np.testing.assert_array_equal(st.xd, xd_ref)
    np.testing.assert_array_equal(st.counts[:4], c_ref[:4])
    assert st.rng_state() == rng.s
    assert st.counts[1] > 300 and st.counts[3] > 30  # both kinds were accepted often


def test_chain_independent_of_skin_and_lists():
    p = grow(300, 3, 0.60, seed=2)
    a = MCState.from_packing(p, seed=5, skin=0.15)
    b = MCState.from_packing(p, seed=5, skin=0.6)
    for _ in range(5):
        a.run(20000, 0.05, 0.2)
        b.run(20000, 0.05, 0.2)
    np.testing.assert_array_equal(a.xd, b.xd)
    np.testing.assert_array_equal(a.counts[:4], b.counts[:4])
    assert a.counts[4] > b.counts[4] > 0  # they did refresh on different schedules
    assert len(overlaps(a.packing())) == 0


def test_swap_only_conserves_diameter_multiset_and_positions():
    p = grow(200, 3, 0.60, seed=4)
    st = MCState.from_packing(p, seed=1)
    pos0, dia0 = st.xd[:, :3].copy(), np.sort(st.diameters)
    st.run(200 * 200, 0.05, 1.0)
    assert st.counts[0] == 0 and st.counts[3] > 1000
    np.testing.assert_array_equal(np.sort(st.diameters), dia0)
    np.testing.assert_array_equal(st.xd[:, :3], pos0)
    assert np.any(st.diameters != p.diameters)
    assert len(overlaps(st.packing())) == 0


def test_restricted_swap_conserves_multiset_and_respects_window():
    p = grow(200, 3, 0.60, seed=4)
    st = MCState.from_packing(p, seed=3)
    pos0, dia0 = st.xd[:, :3].copy(), np.sort(st.diameters)
    w = 0.15
    for _ in range(200):
        before = st.diameters.copy()
        st.run(50, 0.05, 1.0, swap_window=w)
        moved = np.nonzero(st.diameters != before)[0]
        if len(moved) == 2:  # one accepted exchange of two different diameters: within the window
            assert abs(before[moved[0]] - before[moved[1]]) < w
    assert st.counts[0] == 0 and st.counts[3] > 500
    np.testing.assert_array_equal(np.sort(st.diameters), dia0)
    np.testing.assert_array_equal(st.xd[:, :3], pos0)
    assert len(overlaps(st.packing())) == 0


def _tiny_swap_system():
    """5 spheres of distinct diameters far apart except particles 0 and 1 (r = 1.08): they
    cannot hold {1.2, 1.1} or {1.2, 1.0} together. Window 0.15 lets only neighbours in size
    swap (the partner count is 1 at the ends, 2 inside: a non-uniform proposal per particle
    that must still be symmetric per pair). 120 - 24 = 96 allowed assignments."""
    pos = np.array([[0.5, 0.5, 0.5], [1.58, 0.5, 0.5], [0.5, 2.5, 0.5], [2.5, 2.5, 2.5], [2.5, 0.5, 2.5]])
    dia = np.array([0.8, 0.9, 1.0, 1.1, 1.2])
    return Packing(pos, dia, np.full(3, 4.0)), dia


def _state_id(diameters, dia):
    perm = np.searchsorted(dia, diameters)
    return int(sum(int(v) * 5**k for k, v in enumerate(perm)))


def test_restricted_swap_detailed_balance_tiny_system():
    """Swap moves only, window 0.15, on `_tiny_swap_system`. The stationary distribution must
    be uniform over the 96 allowed assignments and the flux a -> b must equal b -> a.
    (1) every single move is recorded; for each unordered pair {a, b} the counts n_ab, n_ba are,
        under detailed balance, a fair split of n_ab + n_ba (chi-square of the differences,
        one dof per pair); (2) the visit counts of the states are uniform (chi-square, 95 dof),
        sampled every 200 moves (the exact chain mixes in far fewer: its second eigenvalue is
        checked below). Each test has a false-alarm rate of 1e-3 (seeded: the outcome is fixed)."""
    import itertools

    p, dia = _tiny_swap_system()
    st = MCState.from_packing(p, seed=21)
    w = 0.15
    r01 = 1.08
    allowed = [q for q in itertools.permutations(dia) if 0.5 * (q[0] + q[1]) <= r01]
    assert len(allowed) == 96
    ids = {_state_id(np.array(q), dia): k for k, q in enumerate(allowed)}
    # the exact chain (independent of the kernel): proposal (1/N)(1/c_i + 1/c_j) per pair
    T = np.zeros((96, 96))
    for k, q in enumerate(allowed):
        q = np.array(q)
        c = np.array([np.sum(np.abs(dia - x) < w) - 1 for x in q])
        for i, j in itertools.combinations(range(5), 2):
            if abs(q[i] - q[j]) < w:
                q2 = q.copy()
                q2[i], q2[j] = q[j], q[i]
                m = ids.get(_state_id(q2, dia))
                if m is not None:
                    T[k, m] += (1 / c[i] + 1 / c[j]) / 5
        T[k, k] = 1 - T[k].sum()
    np.testing.assert_allclose(T, T.T, atol=1e-15)  # symmetric: uniform is stationary
    lam2 = np.sort(np.abs(np.linalg.eigvalsh(T)))[-2]
    assert lam2**200 < 1e-3
    # (1) flux symmetry
    flux = np.zeros((96, 96), np.int64)
    cur = ids[_state_id(st.diameters, dia)]
    for _ in range(30000):
        st.run(1, 0.01, 1.0, swap_window=w)
        nxt = ids[_state_id(st.diameters, dia)]  # KeyError = a forbidden state was reached
        flux[cur, nxt] += 1
        cur = nxt
    a, b = np.triu_indices(96, 1)
    m = flux[a, b] + flux[b, a]
    sel = m > 0
    chi2 = float(((flux[a, b] - flux[b, a])[sel] ** 2 / m[sel]).sum())
    assert stats.chi2.sf(chi2, sel.sum()) > 1e-3, (chi2, sel.sum())
    # (2) uniform visits
    visits = np.zeros(96)
    for _ in range(6000):
        st.run(200, 0.01, 1.0, swap_window=w)
        visits[ids[_state_id(st.diameters, dia)]] += 1
    chi2 = float(((visits - visits.mean()) ** 2 / visits.mean()).sum())
    assert stats.chi2.sf(chi2, 95) > 1e-3, chi2
    np.testing.assert_array_equal(st.xd[:, :3], p.positions)


def test_displacement_only_low_density_positions_uniform():
    """Chi-square of the fractional coordinates of all particles over 200 well-separated
    snapshots (10 bins per axis, 3 axes pooled: 27 dof). False-alarm rate 1e-3 (the run is
    seeded, so the outcome is fixed; the threshold says how unlikely a false failure is)."""
    p = grow(60, 3, 0.03, seed=6)
    st = MCState.from_packing(p, seed=9)
    L = st.box[:3]
    counts = np.zeros((3, 10))
    for _ in range(200):
        st.run(60 * 5, 1.5, 0.0)
        s = np.mod(st.xd[:, :3] / L, 1.0)
        for k in range(3):
            counts[k] += np.histogram(s[:, k], bins=10, range=(0, 1))[0]
    exp = counts.sum(1, keepdims=True) / 10
    chi2 = float(((counts - exp) ** 2 / exp).sum())
    assert stats.chi2.sf(chi2, 27) > 1e-3, chi2
    np.testing.assert_array_equal(st.diameters, p.diameters)  # no swaps


def test_eos_monodisperse_3d_carnahan_starling():
    r = equilibrate(256, 3, 0.45, 3000, seed=1, distribution=MONO)
    cs = float(P.carnahan_starling(0.45))
    # CS is accurate to ~0.3% here; our error bar is ~1.5%
    assert abs(r.compressibility - cs) < max(3 * r.compressibility_error, 0.02 * cs)
    assert r.compressibility_error < 0.03 * cs
    assert len(overlaps(r.packing)) == 0


def test_eos_polydisperse_3d_bmcsl():
    r = equilibrate(256, 3, 0.40, 3000, seed=2)
    ref = r.reference_z
    assert abs(ref - float(P.bmcsl(0.40, r.packing.diameters))) < 1e-12
    # BMCSL is accurate to ~1% for this size ratio at phi = 0.4
    assert abs(r.compressibility - ref) < max(3 * r.compressibility_error, 0.025 * ref)
    assert 0.2 < r.acceptance["displacement"] < 0.5 and r.acceptance["swap"] > 0.1


@pytest.mark.parametrize("dist,phi,ref", [(None, 0.55, "syh"), (MONO, 0.50, "henderson")])
def test_eos_2d(dist, phi, ref):
    r = equilibrate(256, 2, phi, 3000, seed=3, distribution=dist)
    z = float(P.henderson(phi)) if ref == "henderson" else float(P.syh_2d(phi, r.packing.diameters))
    assert abs(r.compressibility - z) < max(3 * r.compressibility_error, 0.02 * z)


def test_diagnostics_fluid_decorrelates():
    r = equilibrate(128, 3, 0.45, 2000, seed=4)
    assert np.all(np.diff(r.msd) > 0)
    assert r.fs[0] > 0.8 and r.fs[-1] < 0.1
    assert 5 < r.k_peak < 8
    assert np.isfinite(r.tau_alpha) and r.lasted_many_tau and r.n_tau == 2000 / r.tau_alpha
    assert tau_alpha([1, 10, 100], [0.9, 0.5, 0.2]) == pytest.approx(
        np.exp(np.log(10) + (np.exp(-1) - 0.5) / (0.2 - 0.5) * np.log(10)))
    assert np.isnan(tau_alpha([1, 2], [0.9, 0.8]))


def test_resume_is_bit_for_bit(tmp_path):
    from granshear.store import Store

    kw = dict(seed=7, checkpoint_every=40, tune_sweeps=60)
    full = equilibrate(100, 3, 0.50, 200, store=Store(tmp_path / "a.h5"), run_name="r", **kw)
    sb = Store(tmp_path / "b.h5")
    part = equilibrate(100, 3, 0.50, 200, store=sb, run_name="r", stop_after=120, **kw)
    assert not part.complete
    res = equilibrate(100, 3, 0.50, 200, store=sb, run_name="r", resume=True, **kw)
    assert res.complete
    np.testing.assert_array_equal(res.packing.positions, full.packing.positions)
    np.testing.assert_array_equal(res.packing.diameters, full.packing.diameters)
    assert res.compressibility == full.compressibility
    np.testing.assert_array_equal(res.fs, full.fs)
    assert res.acceptance == full.acceptance
    stored = sb.read_packing("r")
    np.testing.assert_array_equal(stored.positions, full.packing.positions)
    assert sb.run_attrs("r")["complete"]
    assert stored.info["provenance"]["params"]["phi"] == 0.50
    # a checkpoint resumes under another skin (the chain does not depend on it): same result
    sc = Store(tmp_path / "c.h5")
    equilibrate(300, 3, 0.55, 200, store=sc, run_name="r", stop_after=120, skin=0.45, **kw)
    ref = equilibrate(300, 3, 0.55, 200, skin=0.3, **kw)
    res = equilibrate(300, 3, 0.55, 200, store=sc, run_name="r", resume=True, skin=0.3, **kw)
    np.testing.assert_array_equal(res.packing.positions, ref.packing.positions)
    assert res.compressibility == ref.compressibility
    with pytest.raises(ValueError, match="parameters differ"):
        equilibrate(300, 3, 0.56, 200, store=sc, run_name="r", resume=True, **kw)


def test_bad_input_clear_errors():
    with pytest.raises(ValueError, match="above what swap MC"):
        grow(100, 3, 0.70)
    with pytest.raises(ValueError, match="box too small|more particles"):
        equilibrate(8, 3, 0.5, 10)
    with pytest.raises(ValueError, match="phi"):
        equilibrate(100, 3, 1.2, 10)
    p = random_packing(50, 3, 0.3, seed=1)
    with pytest.raises(ValueError, match="overlapping"):
        MCState.from_packing(p)
    q = grow(64, 3, 0.3, seed=1)
    with pytest.raises(ValueError, match="does not match"):
        equilibrate(64, 3, 0.35, 10, packing=q)
    tilted = Packing(q.positions, q.diameters, q.box, tilt=[0.1, 0, 0])
    with pytest.raises(ValueError, match="orthorhombic"):
        MCState.from_packing(tilted)
    with pytest.raises(ValueError, match="swap_fraction"):
        equilibrate(64, 3, 0.3, 10, swap_fraction=1.5)
    with pytest.raises(ValueError, match="swap_window"):
        equilibrate(64, 3, 0.3, 10, swap_window=-0.1)


def _check_list_invariants(st):
    """Invariants of the incremental lists (kernel.py block comment), checked by brute force."""
    n, box, d = st.n, st.box, st.d
    ref = st.ref[:, :3]
    assert np.all(np.sum((st.xd[:, :3] - ref) ** 2, axis=1) <= 0.25 * st.skin**2 + 1e-12)
    sep = ref[:, None, :] - ref[None, :, :]
    shift = box * np.floor(sep / box + 0.5)
    r = np.sqrt(np.sum((sep - shift) ** 2, axis=2))
    np.fill_diagonal(r, np.inf)
    dsum = 0.5 * (st.xd[:, 3][:, None] + st.xd[:, 3][None, :])
    for i in range(n):
        b = st.nbr[i, : st.nn[i]]
        a = st.nba[i, : st.nna[i]]
        assert len(set(b)) == len(b) and len(set(a)) == len(a)
        fuzzy = np.abs(r[i] - st.rc) < 1e-9
        assert set(b) ^ set(np.flatnonzero(r[i] < st.rc)) <= set(np.flatnonzero(fuzzy))  # B exact
        np.testing.assert_array_equal(st.nsh[i, : st.nn[i]], shift[i, b])  # bitwise the same shifts
        assert set(a) <= set(b)  # A within B ...
        assert set(np.flatnonzero(r[i] < dsum[i] + st.skin - 1e-9)) <= set(a)  # ... and holds every A pair
        np.testing.assert_array_equal(st.ash[i, : st.nna[i]], shift[i, a])
        for j in a:
            assert i in st.nba[j, : st.nna[j]]
        for j in b:
            assert i in st.nbr[j, : st.nn[j]]


@pytest.mark.parametrize("d,phi,n", [(3, 0.58, 400), (2, 0.78, 400)])
def test_cell_mode_lists_and_chain(d, phi, n):
    """Cell-list mode (wrapped references, incremental refresh, list A grown on swaps): the
    chain equals the numpy reference move for move, and the list invariants hold after runs
    with swaps, small steps and steps far beyond the skin (image shifts change)."""
    p = grow(n, d, phi, seed=3)
    st = MCState.from_packing(p, seed=4)
    assert st.ncell3[0] >= 3  # the cell path is the one under test
    xd_ref = st.xd.copy()
    rng = XoshiroPy(st.rng)
    c_ref = np.zeros(5, np.int64)
    st.run(4000, 0.06, 0.3)
    run_moves_numpy(xd_ref, st.box, d, rng, 4000, 0.06, 0.3, c_ref)
    np.testing.assert_array_equal(st.xd, xd_ref)
    assert st.rng_state() == rng.s
    for delta, sf in ((0.06, 0.5), (0.06, 1.0), (0.9, 0.1), (0.06, 0.2)):
        st.run(20 * n, delta, sf)
        _check_list_invariants(st)
    assert st.counts[4] > 100 and st.counts[3] > 100
    assert len(overlaps(st.packing())) == 0
