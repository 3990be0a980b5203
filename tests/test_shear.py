"""AQS simple shear, flips, store/resume, cyclic shear, decompression (granshear.shear).

Systems: N = 32-48, d = 2 and 3, k_v = 1e3, FIRE at the paper's tolerance (mean residual force
per particle < 1e-11) unless a test says otherwise. Start packings are random packings
minimised at a packing fraction a little above jamming (P ~ 5-10 in units k_v = 1e3).
"""
import functools
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from granshear import shear
from granshear.contacts import coordination, find_contacts, virial_stress
from granshear.lammps_runtime import FireParams, LammpsSession, NotConvergedError
from granshear.packing import random_packing
from granshear.store import Store

PHI = {2: 0.86, 3: 0.68}


@functools.lru_cache(maxsize=None)
def _jammed_cached(n, d, seed, phi):
    p = random_packing(n, d, phi, seed=seed)
    with LammpsSession(p) as s:
        s.minimize(FireParams(tol=1e-11))
        return s.packing()


def jammed(n=48, d=2, seed=1, phi=None):
    """A minimised packing above jamming (copy; cached)."""
    return _jammed_cached(n, d, seed, PHI[d] if phi is None else phi).copy()


def sheared_affinely(p, eps):
    """Affine simple shear of a packing at strain 0 to strain eps (reduced cell), not minimised."""
    q = p.copy()
    q.positions[:, 0] += eps * q.positions[:, 1]
    q.tilt[0] = eps * q.box[1]
    q.info["strain"] = eps
    return q


# ---------------------------------------------------------------------- records and stress
@pytest.mark.parametrize("d", [2, 3])
def test_aqs_records_and_stress_from_contacts(d):
    """Per-step records are complete and the paper's stress/pressure from the contact list of
    each stored configuration agree with LAMMPS' virial to ~1e-10 (relative)."""
    p = jammed(48, d)
    seen = []
    res = shear.aqs(p, 2e-3, 1e-4, snapshot_strains=[1e-3], observers=[lambda st: seen.append(st.index)])
    assert res.n_steps == 20 and seen == list(range(21))
    np.testing.assert_allclose(res.strain, np.arange(21) * 1e-4, rtol=0, atol=1e-15)
    assert np.all(res.iterations[1:] > 0) and res.iterations[0] == 0
    assert np.all(res.mean_force < 1e-11)                      # paper's rule at every step
    assert np.all(np.diff(res.stress) != 0)
    for label, row in (("step0000010", 10), ("final", 20)):
        q = res.snapshots[label]
        assert q.info["strain"] == pytest.approx(res.strain[row], abs=1e-15)
        assert q.strain == pytest.approx(res.strain[row], abs=1e-14)   # tilt = eps * L_y
        v = virial_stress(q)
        scale = abs(res.pressure[row])
        assert abs(v["sigma"] - res.stress[row]) < 1e-10 * scale
        assert abs(v["pressure"] - res.pressure[row]) < 1e-10 * scale
        assert v["energy_per_particle"] == pytest.approx(res.energy[row], rel=1e-10)
        assert coordination(q)["z"] == pytest.approx(res.z[row], abs=1e-12)
    # the final packing carries the box tilt of the last strain, volume unchanged
    assert res.packing.volume == pytest.approx(p.volume, rel=1e-13)


def test_iter_shear_is_a_generator_without_io():
    p = jammed(32, 2)
    with LammpsSession(p) as s:
        gen = shear.iter_shear(s, [1e-4, 2e-4], start_strain=0.0)
        st1 = next(gen)
        assert st1.index == 1 and st1.strain == 1e-4 and st1.iterations > 0
        st2 = next(gen)
        assert st2.strain == 2e-4 and st2.packing.strain == pytest.approx(2e-4, abs=1e-14)
        with pytest.raises(StopIteration):
            next(gen)


# ---------------------------------------------------------------------- tilt flips
def _observe(s):
    o = s.observables()
    pk = s.packing()
    c = find_contacts(pk)
    key = np.lexsort(c.pairs.T[::-1])
    return o, pk, c.pairs[key], c.distances[key]


@pytest.mark.parametrize("d", [2, 3])
def test_flip_changes_nothing(d):
    """A flip xy -> xy - L_x (same lattice, no remap) leaves energy, stress, pressure, forces and
    the contact network unchanged (to round-off), and an AQS step across the flip gives the same
    state as the same step done with LAMMPS' large tilt (no flip)."""
    p0 = jammed(48, d)
    lx, ly = p0.box[0], p0.box[1]
    eps_flip = 0.5 * lx / ly
    start = sheared_affinely(p0, eps_flip - 1.5e-4)
    with LammpsSession(start) as s:
        s.minimize(FireParams(tol=1e-11))
        start = s.packing(strain=eps_flip - 1.5e-4)
        # (a) the flip alone
        o1, pk1, pairs1, r1 = _observe(s)
        tilt = s.box()[1][0]
        s.command(f"change_box all xy final {float(tilt - lx)!r} units box")
        o2, pk2, pairs2, r2 = _observe(s)
    assert pk2.tilt[0] == pytest.approx(tilt - lx)
    for k in ("energy_per_particle", "pressure"):
        assert o2[k] == pytest.approx(o1[k], rel=1e-12)
    assert abs(o2["shear_stress"] - o1["shear_stress"]) < 1e-12 * o1["pressure"]
    assert o2["max_force"] < 1e-9
    np.testing.assert_array_equal(pairs1, pairs2)
    np.testing.assert_allclose(r1, r2, rtol=1e-13)

    # (b) AQS across the flip (granshear) vs. unreduced large tilt (LAMMPS allows it)
    res = shear.aqs(start, eps_flip + 1.5e-4, 1e-4)
    assert list(res.flips) == [0, 0, 1, 1]
    assert abs(res.packing.tilt[0]) <= 0.5 * lx + 1e-12
    with LammpsSession(start) as s:
        ref = []
        for e in res.strain[1:]:
            s.command(f"change_box all xy final {float(e * ly)!r} remap units box")
            s.minimize(FireParams(tol=1e-11))
            ref.append(s.observables())
    for k, o in enumerate(ref, start=1):
        assert o["energy_per_particle"] == pytest.approx(res.energy[k], rel=1e-8)
        assert abs(o["shear_stress"] - res.stress[k]) < 1e-8 * res.pressure[k]
        assert o["pressure"] == pytest.approx(res.pressure[k], rel=1e-8)


def test_large_strain_past_several_flips():
    """eps up to 1.6 (two flips in a square box): the tilt stays in the reduced cell, the total
    strain is kept in info['strain'], and the stress of the final state matches its contacts.
    Coarse steps (0.04) keep the test short; the flip logic does not depend on the step."""
    p = jammed(32, 2)
    res = shear.aqs(p, 1.6, 0.04)
    q = res.packing
    assert shear.total_strain(q) == pytest.approx(1.6, abs=1e-14)
    assert q.info["tilt_flips"] == 2 and res.flips[-1] == 2
    assert abs(q.tilt[0]) <= 0.5 * q.box[0] + 1e-12
    assert q.tilt[0] == pytest.approx(1.6 * q.box[1] - 2 * q.box[0], abs=1e-12)
    assert set(np.unique(res.flips)) == {0, 1, 2}
    v = virial_stress(q)
    assert abs(v["sigma"] - res.stress[-1]) < 1e-10 * res.pressure[-1]


# ---------------------------------------------------------------------- store and resume
_CHILD = r"""
import sys
from granshear.store import Store
from granshear import shear
st = Store(sys.argv[1])
p = st.read_packing("start")
shear.aqs(p, 60e-4, 1e-4, store=st, run="aqs", flush_every=3, flush_seconds=1e9)
"""


def test_resume_after_kill_equals_uninterrupted(tmp_path):
    """A run killed (SIGKILL) mid-way resumes from its last checkpoint and gives the
    uninterrupted run's curve bit for bit (both restart LAMMPS at every checkpoint,
    granshear.shear.checkpoints; more kill points in test_exact_resume.py)."""
    p = jammed(32, 2)
    path = tmp_path / "run.h5"
    st = Store(path)
    st.write_packing("start", p)
    child = subprocess.Popen([sys.executable, "-c", _CHILD, str(path)], stderr=subprocess.PIPE)
    t0 = time.time()
    killed_at = None
    while time.time() - t0 < 60:
        if child.poll() is not None:
            break
        try:
            if st.has_run("aqs") and st.run_attrs("aqs")["last_complete_step"] >= 8:
                killed_at = st.run_attrs("aqs")["last_complete_step"]
                os.kill(child.pid, signal.SIGKILL)
                break
        except (OSError, KeyError):
            pass
        time.sleep(0.02)
    child.wait(timeout=30)
    assert killed_at is not None, f"child ended before it could be killed: {child.stderr.read()[-2000:]}"
    a = st.run_attrs("aqs")
    assert not a["complete"] and 8 <= a["last_complete_step"] < 60
    resumed = shear.aqs(p, 60e-4, 1e-4, store=st, run="aqs", flush_every=3, flush_seconds=1e9)
    assert 8 <= resumed.resumed_from < 60
    assert st.run_attrs("aqs")["complete"]
    full = shear.aqs(p, 60e-4, 1e-4, flush_every=3)
    assert resumed.n_steps == full.n_steps == 60
    np.testing.assert_array_equal(resumed.step, np.arange(61))
    for col in ("strain", "stress", "pressure", "energy", "iterations"):
        np.testing.assert_array_equal(getattr(resumed, col), getattr(full, col))
    # calling again on a complete run returns the stored result without recomputing
    again = shear.aqs(p, 60e-4, 1e-4, store=st, run="aqs")
    np.testing.assert_array_equal(again.stress, resumed.stress)
    # other parameters on the same run name are refused
    with pytest.raises(ValueError, match="other parameters"):
        shear.aqs(p, 60e-4, 2e-4, store=st, run="aqs")


# ---------------------------------------------------------------------- bad input
def test_bad_input_is_refused_and_nothing_stored_is_lost(tmp_path):
    p = jammed(32, 2)
    with pytest.raises(ValueError, match="step"):
        shear.aqs(p, 1e-3, 0.0)
    with pytest.raises(ValueError, match="step"):
        shear.aqs(p, 1e-3, -1e-4)
    with pytest.raises(ValueError, match="larger than"):
        shear.aqs(p, -1e-3, 1e-4)
    with pytest.raises(ValueError, match="waypoints must start"):
        shear.cycle(p, None, 1e-4, waypoints=[1e-3, 0.0])
    with pytest.raises(ValueError, match="strain_max"):
        shear.cycle(p, -0.1, 1e-4)
    with pytest.raises(TypeError, match="unknown minimiser parameter"):
        shear.aqs(p, 1e-3, 1e-4, tolerance=1e-9)
    # a parameter of another minimiser: routed to the minimiser, which names its owner
    with pytest.raises(TypeError, match="'plbfgs_memory' belongs to minimizer='plbfgs'"):
        shear.aqs(p, 1e-3, 1e-4, plbfgs_memory=20)
    with pytest.raises(ValueError, match="plbfgs_memory"):
        shear.aqs(p, 1e-3, 1e-4, minimizer="plbfgs", plbfgs_memory=0)
    raw = random_packing(32, 2, 0.86, seed=3)
    with pytest.raises(ValueError, match="not at mechanical equilibrium"):
        shear.aqs(raw, 1e-3, 1e-4)
    with pytest.raises(ValueError, match="not at mechanical equilibrium"):
        shear.decompress_to_jamming(raw)
    # a minimiser that cannot converge: clear error, the stored steps survive
    st = Store(tmp_path / "s.h5")
    shear.aqs(p, 3e-4, 1e-4, store=st, run="ok")
    before = st.read_log("ok")
    with pytest.raises(NotConvergedError):
        shear.aqs(p, 1e-3, 1e-4, store=st, run="bad", maxiter=5, flush_every=1)
    np.testing.assert_array_equal(st.read_log("ok")["stress"], before["stress"])
    assert not st.run_attrs("bad")["complete"] and st.run_attrs("bad")["last_complete_step"] == 0
    with pytest.raises(FileExistsError):
        shear.aqs(p, 3e-4, 1e-4, store=st, run="ok", resume=False)


def test_strain_path():
    np.testing.assert_allclose(shear.strain_path([0, 3e-4, -1e-4], 1e-4), [0, 1e-4, 2e-4, 3e-4, 2e-4, 1e-4, 0, -1e-4],
                               atol=1e-18)
    assert len(shear.strain_path([0.0, 0.5], 1e-4)) == 5001
    assert shear.strain_path([0.0, 0.5], 1e-4)[-1] == 0.5


# ---------------------------------------------------------------------- cyclic shear
def test_cycle_reversible_below_yield_and_residual_stress():
    """Small reversal strain: the unloading branch retraces the loading one and the residual
    stress Delta sigma = sigma_before(0) - sigma_after(0) vanishes (no plastic event in 0..2e-3
    for this packing); a large one (0.15, past yielding, coarse step 5e-3) leaves a residual
    stress of the order of the stress itself. (Seed 4: its AQS curve has no stress drop up to
    eps = 2e-3, checked once; seed 1 has one at eps = 3e-4.)"""
    p = jammed(48, 3, seed=4)
    c = shear.cycle(p, 2e-3, 2e-4)
    assert c.strain[10] == pytest.approx(2e-3) and c.strain[-1] == 0.0
    fwd, back = c.stress[:11], c.stress[10:][::-1]
    assert np.max(np.abs(fwd - back)) < 1e-7 * c.pressure[0]
    assert abs(c.residual_stress) < 1e-7 * c.pressure[0]
    big = shear.cycle(p, 0.15, 5e-3)
    assert abs(big.residual_stress) > 1e-2 * np.max(np.abs(big.stress))
    sym = shear.cycle(p, 1e-3, 5e-4, symmetric=True)
    np.testing.assert_allclose(sym.strain, [0, 5e-4, 1e-3, 5e-4, 0, -5e-4, -1e-3, -5e-4, 0], atol=1e-15)


def test_mechanical_anneal_stops_when_unjammed_for_a_cycle():
    """Below jamming the first cycle stays unjammed (E/N < 1e-13 throughout): annealing stops
    after one cycle; the packing is then compressed to P0 (coarse dphi = 2e-3 for speed)."""
    p = random_packing(32, 2, 0.78, seed=5)
    r = shear.mechanical_anneal(p, strain_max=0.01, step=1e-3, max_cycles=3, p0=0.1, dphi=2e-3)
    assert r.converged and r.cycles == 1 and r.max_energy_per_cycle[0] < 1e-13
    assert r.pressure >= 0.1 and r.packing.phi > r.packing_unjammed.phi
    assert len(r.log["strain"]) == 40


def test_mechanical_anneal_unconverged_raises_with_the_partial_result():
    """Far above jamming (2D, phi = 0.9) a cycle of +-0.01 never unjams: after max_cycles = 2 the
    annealing raises NotConvergedError carrying the partial AnnealResult (converged False, E/N of
    each cycle above e_jam, not compressed); allow_unconverged=True returns it flagged, compressed
    to P >= P0 (here the state is already far above P0 = 0.1: no compression step)."""
    p = random_packing(32, 2, 0.9, seed=5)
    with pytest.raises(NotConvergedError, match="did not converge") as exc:
        shear.mechanical_anneal(p, strain_max=0.01, step=2e-3, max_cycles=2, p0=0.1, dphi=2e-3)
    r = exc.value.result
    assert not r.converged and r.cycles == 2 and r.packing is None
    assert np.all(r.max_energy_per_cycle > 1e-13) and r.pressure > 0.1
    assert r.phi == pytest.approx(0.9, abs=1e-12) and len(r.log["strain"]) == 2 * 20
    ok = shear.mechanical_anneal(p, strain_max=0.01, step=2e-3, max_cycles=2, p0=0.1, dphi=2e-3,
                                 allow_unconverged=True)
    assert not ok.converged and ok.cycles == 2 and ok.pressure >= 0.1
    assert ok.phi == pytest.approx(0.9, abs=1e-12)  # already above P0: not compressed further
    assert ok.pressure == pytest.approx(r.pressure, rel=1e-9)


# ---------------------------------------------------------------------- decompression at fixed strain
def test_decompress_to_jamming_keeps_strain():
    """phi_j(eps): decompression at fixed strain with the paper's pressure-dependent steps stops
    at the first unjammed state; the strain (tilt/L_y) is unchanged. A coarse pre-decompression
    (dphi = -1e-3) brings the packing near jamming first to keep the test short."""
    p = jammed(32, 2)
    r0 = shear.aqs(p, 0.01, 1e-3).packing
    coarse = shear.decompress_to_jamming(r0, schedule=lambda P: -1e-3)
    assert coarse.phi_j - coarse.phi_unjammed == pytest.approx(1e-3, rel=1e-6)
    r = shear.decompress_to_jamming(coarse.packing)
    assert r.strain == pytest.approx(0.01)
    assert r.packing.strain == pytest.approx(0.01, abs=1e-12)
    assert r.packing_unjammed.strain == pytest.approx(0.01, abs=1e-12)
    assert r.log["energy"][-1] < 1e-13 < r.log["energy"][-2]
    assert r.pressure_jammed < 0.03                                 # reached the finest-step regime
    assert r.phi_j - r.phi_unjammed == pytest.approx(1e-6, rel=1e-6)
    assert coarse.phi_unjammed < r.phi_j <= coarse.phi_j + 1e-12
    steps = -np.diff(r.log["phi"])
    assert set(np.round(steps / 1e-6, 6)) <= {100.0, 25.0, 5.0, 1.0}


def test_decompress_resume_gives_the_same_phi_j(tmp_path):
    """A decompression stopped after k of its steps (max_steps = k: NotConvergedError, the k
    steps stored) and called again resumes from its last checkpoint (every flush_every = 2
    steps, before step k) and is bit for bit the uninterrupted run with the same checkpoint
    interval: same phi path, pressures, phi_j and phi_unjammed; a complete run is then returned
    from the store."""
    p = jammed(32, 2)
    r0 = shear.aqs(p, 0.01, 1e-3).packing
    sched = lambda P: -1e-3 if P > 0.5 else -2e-4  # noqa: E731  (two bands, crossed after the stop)
    ref = shear.decompress_to_jamming(r0, schedule=sched, flush_every=2)
    assert ref.jammed_input and ref.steps >= 6
    k = ref.steps // 2
    st = Store(tmp_path / "d.h5")
    with pytest.raises(NotConvergedError, match="resume") as exc:
        shear.decompress_to_jamming(r0, schedule=sched, store=st, run="dec", max_steps=k, flush_every=2)
    assert exc.value.result["steps"] == k
    a = st.run_attrs("dec")
    assert not a["complete"] and a["last_complete_step"] == k
    np.testing.assert_allclose(st.read_log("dec")["phi"], ref.log["phi"][:k + 1], rtol=0, atol=1e-13)
    res = shear.decompress_to_jamming(r0, schedule=sched, store=st, run="dec", flush_every=2)
    assert res.resumed_from == 2 * ((k - 1) // 2) and res.steps == ref.steps
    assert res.phi_j == ref.phi_j and res.phi_unjammed == ref.phi_unjammed
    for col in ("phi", "pressure", "stress", "energy", "iterations"):
        np.testing.assert_array_equal(res.log[col], ref.log[col])
        np.testing.assert_array_equal(st.read_log("dec")[col], ref.log[col])
    assert res.log["energy"][-1] < 1e-13 < res.log["energy"][-2]
    assert st.run_attrs("dec")["complete"] and st.run_attrs("dec")["result"]["phi_j"] == pytest.approx(ref.phi_j)
    assert st.read_run_packing("dec", "jammed").phi == pytest.approx(ref.phi_j, abs=1e-12)
    again = shear.decompress_to_jamming(r0, schedule=sched, store=st, run="dec")
    assert again.resumed_from == -1 and again.phi_j == res.phi_j and again.steps == res.steps
    with pytest.raises(ValueError, match="other parameters"):
        shear.decompress_to_jamming(r0, schedule=sched, store=st, run="dec", e_jam=1e-12)
    with pytest.raises(FileExistsError):
        shear.decompress_to_jamming(r0, schedule=sched, store=st, run="dec", resume=False)


def test_decompress_unjammed_input_is_flagged_with_a_bound(tmp_path):
    """An input that is already unjammed (E/N < e_jam) is not decompressed: jammed_input False,
    phi_j NaN, and phi_j > phi_j_lower = the input's phi (the state is unjammed there); stored as
    a complete run with that result."""
    p = jammed(32, 2)
    ref = shear.decompress_to_jamming(p, schedule=lambda P: -2e-3)
    u = ref.packing_unjammed
    assert ref.log["energy"][-1] < 1e-13
    st = Store(tmp_path / "u.h5")
    r = shear.decompress_to_jamming(u, store=st, run="u")
    assert not r.jammed_input and np.isnan(r.phi_j) and r.packing is None and r.steps == 0
    assert r.phi_j_lower == pytest.approx(u.phi, abs=1e-14) and r.phi_j_lower < ref.phi_j
    assert r.log["energy"][0] < 1e-13 and len(r.log["phi"]) == 1
    a = st.run_attrs("u")
    assert a["complete"] and a["result"]["unjammed"] and a["result"]["phi_j_lower"] == pytest.approx(u.phi)
    back = shear.decompress_to_jamming(u, store=st, run="u")
    assert not back.jammed_input and np.isnan(back.phi_j) and back.phi_j_lower == pytest.approx(u.phi)


# ---------------------------------------------------------------------- CLI
def test_cli_shear_cycle_decompress(tmp_path, capsys):
    import argparse

    from granshear import cli_shear

    ap = argparse.ArgumentParser(prog="granshear")
    sub = ap.add_subparsers(dest="command")
    cli_shear.add_parsers(sub)
    path = tmp_path / "c.h5"
    st = Store(path)
    st.write_packing("start", jammed(32, 2))
    args = ap.parse_args(["shear", "--input", f"{path}:start", "--max-strain", "5e-4", "--step", "1e-4",
                          "--out", str(path), "--name", "s", "--snapshots", "3e-4", "--quiet"])
    args.func(args)
    log = st.read_log("s")
    assert len(log["stress"]) == 6 and st.run_attrs("s")["complete"]
    assert "step0000003" in st.run_packings("s")
    args = ap.parse_args(["cycle", "--input", f"{path}:start", "--strain-max", "2e-4", "--step", "1e-4",
                          "--out", str(path), "--name", "c", "--quiet"])
    args.func(args)
    assert len(st.read_log("c")["strain"]) == 5
    args = ap.parse_args(["decompress", "--input", f"{path}:s/final", "--out", str(path), "--name", "dj",
                          "--dphi", "1e-3", "--quiet"])
    args.func(args)
    assert st.run_attrs("dj")["result"]["phi_j"] > 0.8
    out = capsys.readouterr().out
    assert "phi_j" in out
    args = ap.parse_args(["shear", "--input", f"{path}:start", "--max-strain", "2e-3", "--step", "1e-4",
                          "--max-step", "5e-4", "--out", str(path), "--name", "ad", "--quiet"])
    args.func(args)
    lg = st.read_log("ad")
    assert lg["strain"][-1] == pytest.approx(2e-3) and len(lg["strain"]) < 21 and "fine_index" in lg
    assert st.run_attrs("ad")["params"]["controller"]["max_step"] == 5e-4
    # --minimizer: stored with the run, the same curve as the paper's FIRE on this elastic stretch
    args = ap.parse_args(["shear", "--input", f"{path}:start", "--max-strain", "5e-4", "--step", "1e-4",
                          "--out", str(path), "--name", "pl", "--minimizer", "plbfgs", "--quiet"])
    args.func(args)
    assert "plbfgs_memory" in st.run_attrs("pl")["params"]["minimizer"]
    assert np.allclose(st.read_log("pl")["stress"], log["stress"], rtol=0, atol=1e-9 * np.max(log["pressure"]))
    args = ap.parse_args(["shear", "--input", f"{path}:start", "--max-strain", "5e-4", "--out", str(path),
                          "--name", "x", "--minimizer", "plbfgs", "--min-style", "cg", "--quiet"])
    with pytest.raises(SystemExit, match="conflict"):
        args.func(args)


def test_stored_run_refuses_another_kind(tmp_path):
    """The shared store/resume check (aqs, cycle, decompression, frictional pipeline): a run of
    another kind under the same name is refused, the same kind resumes."""
    from granshear.packing import random_packing
    from granshear.shear import _stored_run
    from granshear.store import Store

    p = random_packing(8, 2, 0.5, seed=0)
    st = Store(tmp_path / "s.h5")
    st.create_run("r", "aqs", {"a": 1})
    st.append_log("r", {}, snapshots={"initial": p})
    with pytest.raises(ValueError, match="is a 'aqs' run, not 'frictional_aqs'"):
        _stored_run(st, "r", {"a": 1}, p, resume=True, overwrite=False, kind="frictional_aqs")
    _, attrs, _ = _stored_run(st, "r", {"a": 1}, p, resume=True, overwrite=False, kind="aqs")
    assert attrs["kind"] == "aqs"
    # a run of another kind without an 'initial' packing (a quench run, a swap-MC run) is
    # refused too, never treated as half-created and replaced (issue 16, case 1)
    st.create_run("q", "quench", {"p0": 0.01})
    with pytest.raises(ValueError, match="is a 'quench' run, not 'aqs'.*overwrite"):
        _stored_run(st, "q", {"kind": "aqs"}, p, resume=True, overwrite=False)
    assert st.run_attrs("q")["kind"] == "quench"
    _, attrs, ow = _stored_run(st, "q", {"kind": "aqs"}, p, resume=True, overwrite=True)
    assert attrs is None and ow
