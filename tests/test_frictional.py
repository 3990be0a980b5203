"""The 2D frictional model (SM S8): LAMMPS' contact law against the paper's formulas on two
grains, the damped-dynamics minimiser, and the protocols on small packings (N <= 64)."""
import math
from pathlib import Path

import numpy as np
import pytest

from granshear.frictional import (FrictionalModel, FrictionalSession, RelaxParams, contact_force_reference,
                                  frictional_packing, grain_masses, tangential_step)
from granshear.lammps_runtime import NotConvergedError
from granshear.packing import Packing

DL, DS = 1.0, 1.0 / 1.4


def _pair(xk, xl, dk=DL, dl=DS, model=None, box=10.0):
    p = Packing(positions=np.array([xk, xl], dtype=float), diameters=np.array([dk, dl]), box=np.array([box, box]), d=2)
    return FrictionalSession(p, model=model)


def _state(s, i, v=(0.0, 0.0), w=0.0):
    s.command(f"set atom {i} vx {float(v[0])!r} vy {float(v[1])!r} omega 0.0 0.0 {float(w)!r}")


# ---------------------------------------------------------------------- force law, two grains
def test_masses_equal_density():
    with _pair([4.0, 5.0], [4.8, 5.1]) as s:
        np.testing.assert_allclose(s.masses(), [1.0, 1 / 1.96], rtol=1e-12)
    np.testing.assert_allclose(grain_masses([DL, DS]), [1.0, 1 / 1.96])


def test_two_grain_force_and_torque_equal_formulas():
    """Spring + normal dashpot + tangential dashpot with rotations (u^t = 0 on first contact)."""
    xk, xl = np.array([4.0, 5.0]), np.array([4.8, 5.1])
    vk, vl, wk, wl = np.array([0.01, -0.02]), np.array([-0.005, 0.01]), 0.3, -0.1
    with _pair(xk, xl) as s:
        _state(s, 1, vk, wk)
        _state(s, 2, vl, wl)
        s.command("run 0 post no")
        f, t = s.forces(), s.torques()
    ref = contact_force_reference(xk, xl, DL, DS, vk, vl, wk, wl)
    np.testing.assert_allclose(f[0], ref["force_k"], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(f[1], -ref["force_k"], rtol=1e-12, atol=1e-12)
    # LAMMPS' torque arm is D/2 - overlap/2 (contact point mid-overlap): exact with that arm ...
    lam = contact_force_reference(xk, xl, DL, DS, vk, vl, wk, wl, torque_arm="lammps")
    np.testing.assert_allclose(t, [lam["torque_k"], lam["torque_l"]], rtol=1e-12)
    # ... and within overlap/D of the paper's arm D/2
    delta = 0.5 * (DL + DS) - np.hypot(*(xk - xl))
    np.testing.assert_allclose(t, [ref["torque_k"], ref["torque_l"]], rtol=1.01 * delta / DS)
    assert abs(t[0] / ref["torque_k"] - (1 - delta / DL)) < 1e-12


def test_coulomb_cap_includes_normal_dashpot():
    """|F^t| = mu_f |F^n| with F^n = spring + normal dashpot, along the trial force. One MD step
    (no integrator: positions fixed) stores u^t = v^t dt first. LAMMPS quirk (documented): with
    u^t = 0 exactly (the setup evaluation of a new contact) a dashpot force above the cap gives
    F^t = 0 instead of the capped force."""
    xk, xl = np.array([4.0, 5.0]), np.array([4.85, 5.0])
    vk, vl, wk = np.array([0.02, 3.0]), np.array([-0.01, -1.0]), 2.0
    dt = 0.002
    for mu in (1.0, 0.3):
        model = FrictionalModel(mu=mu)
        with _pair(xk, xl, model=model) as s:
            _state(s, 1, vk, wk)
            _state(s, 2, vl, 0.0)
            s.command("run 0 post no")
            f0 = s.forces()[0]
            s.command(f"timestep {dt}")
            s.command("run 1 post no")
            f = s.forces()[0]
        ref0 = contact_force_reference(xk, xl, DL, DS, vk, vl, wk, 0.0, model=model)
        np.testing.assert_allclose(f0, ref0["fn"], rtol=1e-12, atol=1e-12)      # the quirk: F^t = 0
        ref = contact_force_reference(xk, xl, DL, DS, vk, vl, wk, 0.0, u=ref0["vt"] * dt, model=model)
        assert ref["slipping"]
        np.testing.assert_allclose(f, ref["force_k"], rtol=1e-12, atol=1e-12)
        ft = f - ref["fn"]
        assert abs(np.hypot(*ft) - mu * np.hypot(*ref["fn"])) < 1e-10 * np.hypot(*ref["fn"])
        # the dashpot matters here: the cap from the spring alone would differ
        assert abs(np.hypot(*ref["fn"]) - 1e3 * (0.5 * (DL + DS) - 0.85)) > 0.01


def _rolling_run(rule_check=True):
    """Grain 2 spun at fixed positions (no integrator): u^t grows by D_l w dt per step, then slips;
    then the overlap is halved (|F^n| halves) and the spin reversed."""
    model = FrictionalModel()
    dt = 0.02  # no integrator: any step; the dashpot (zeta^t D w/2 = 0.56) stays below the caps
    xk, xl = np.array([4.0, 5.0]), np.array([4.85, 5.0])
    out = []
    with _pair(xk, xl, model=model) as s:
        s.command(f"timestep {dt}")
        w = 0.05
        _state(s, 2, (0.0, 0.0), w)
        for _ in range(300):
            s.command("run 1 post no")
            out.append(("load", s.forces()[0].copy(), w, 0.85))
        s.command("set atom 2 omega 0.0 0.0 0.0")
        delta = 0.5 * (DL + DS) - 0.85
        s.command(f"displace_atoms all move 0.0 0.0 0.0 units box")
        s.command(f"set atom 2 x {4.85 + delta / 2!r}")
        w = -0.05  # slow reversal: the dashpot stays below the cap
        _state(s, 2, (0.0, 0.0), w)
        for _ in range(300):
            s.command("run 1 post no")
            out.append(("unload", s.forces()[0].copy(), w, 0.85 + delta / 2))
    return model, dt, out


def test_tangential_history_and_slip_rule():
    """Stick: F^t = -k^t u^t - zeta^t v^t with u^t = sum v^t dt. Slip: |F^t| = mu_f |F^n|. After
    slip LAMMPS resets u^t to the Coulomb length (rule 'lammps'); the paper keeps it (rule
    'paper'): both give the same forces until |F^n| drops during the slip. Then, on a slow
    reversal, LAMMPS' F^t falls at once (k^t |v^t| per unit time) while the paper's rule keeps
    |F~t| above the new cap, u^t frozen and F^t at the cap. NOTE: LAMMPS also applies its reset
    in the setup evaluation at the start of every 'run' (history increments only in steps)."""
    model, dt, out = _rolling_run()
    u = {r: np.zeros(2) for r in ("paper", "lammps")}
    n = np.array([-1.0, 0.0])  # from grain 2 to grain 1 (k = 1 at smaller x)
    tz = np.array([-n[1], n[0]])
    dev = {"paper": [], "lammps": []}
    slipped = False
    for k, (phase, f, w, x2) in enumerate(out):
        fn_mag = model.kn * (0.5 * (DL + DS) - x2)  # x2: separation r
        vt = -0.5 * DS * w * tz
        for rule in u:
            # each 'run 1' = the setup evaluation (no increment, but LAMMPS applies its slip reset
            # there too) + one step
            u[rule], _, _ = tangential_step(u[rule], vt, fn_mag, 0.0, model, rule)
            u[rule], ft, slip = tangential_step(u[rule], vt, fn_mag, dt, model, rule)
            dev[rule].append(np.hypot(*(f - (fn_mag * n + ft))))
        slipped |= slip
    assert slipped
    dev = {k: np.array(v) for k, v in dev.items()}
    assert dev["lammps"].max() < 1e-9                     # LAMMPS = 'lammps' rule to round-off
    assert dev["paper"][:300].max() < 1e-9                # loading (stick, then slip at fixed F^n): same
    assert dev["paper"][300:].max() > 1.0                 # after |F^n| halves and reversal: differ
    cap2 = 0.5 * model.kn * (0.5 * (DL + DS) - 0.85)
    assert abs(out[299][1][1]) == pytest.approx(2 * cap2, rel=1e-12)      # slipping at the first cap
    assert out[-1][1][1] == pytest.approx(cap2, rel=1e-9)                  # LAMMPS: reversed, slipping back
    assert u["paper"][1] * model.kt > 1.5 * cap2                          # paper: u^t frozen above the new cap


# ---------------------------------------------------------------------- affine shear and the history
@pytest.mark.parametrize("xl", [[4.5, 5.68], [4.5, 9.52]], ids=["inside", "across_y_boundary"])
def test_affine_shear_advances_tangential_history(xl):
    """shear_to(eps, affine_history=True) adds the affine tangential displacement
    d_eps dy (x - n_x n) to u^t (also for a contact through the sheared boundary); False leaves
    u^t = 0. Checked through F^t = -k^t u^t at rest (first order in d_eps)."""
    xk = [4.0, 5.0] if xl[1] < 9 else [4.0, 0.2]
    d = np.array(xk) - np.array(xl)
    d -= np.round(d / 10.0) * 10.0
    n = d / np.hypot(*d)
    deps = 1e-3
    du = deps * d[1] * (np.array([1.0, 0.0]) - n[0] * n)
    d2 = d + np.array([deps * d[1], 0.0])
    n2 = d2 / np.hypot(*d2)
    t2 = np.array([-n2[1], n2[0]])
    for ah in (True, False):
        with _pair(xk, xl) as s:
            s.command("run 0 post no")
            s.shear_to(deps, affine_history=ah)
            s.command("run 0 post no")
            f = s.forces()[0]
            assert s.box()[1][0] == pytest.approx(deps * 10.0, rel=1e-12)
            assert s.packing().info["strain"] == deps
        expected = -0.2e3 * np.hypot(*du) * np.sign(du @ t2) if ah else 0.0
        assert f @ t2 == pytest.approx(expected, rel=1e-5, abs=1e-12)
        assert f @ n2 == pytest.approx(1e3 * (0.5 * (DL + DS) - np.hypot(*d2)), rel=1e-4)


# ---------------------------------------------------------------------- the minimiser
@pytest.mark.parametrize("method", ["lammps", "python"])
def test_small_packing_reaches_stopping_rule(method):
    """N = 32 at phi = 0.80 (jammed, P ~ 6): both implementations stop with mean |F| and mean
    |torque| < 5e-9 at zero velocity, after zeroing the velocities at least once."""
    p = frictional_packing(32, 0.80, seed=1)
    with FrictionalSession(p) as s:
        r = s.relax(RelaxParams(method=method, max_steps=50_000))
        assert r.converged and r.zeroings > 0 and 1000 < r.steps < 50_000
        f, t = np.hypot(*s.forces().T), np.abs(s.torques())
        assert f.mean() < 5e-9 * (1 + 1e-3) and t.mean() < 5e-9 * (1 + 1e-3)
        assert np.all(s.velocities() == 0) and np.all(s.omegas() == 0)
        assert 1.0 < s.pressure() < 20.0


def test_not_converged_is_an_error():
    p = frictional_packing(32, 0.80, seed=1)
    with FrictionalSession(p) as s:
        with pytest.raises(NotConvergedError) as ei:
            s.relax(RelaxParams(max_steps=200))
        assert ei.value.result.steps == 200 and not ei.value.result.converged
    with pytest.raises(ValueError, match="method"):
        RelaxParams(method="fire").validate()


# ---------------------------------------------------------------------- protocols
def test_friction_lowers_the_jamming_fraction():
    """Same random start (N = 32, phi = 0.75, seeds 0 and 2), same compression (dphi = 2e-3,
    damped dynamics to 5e-9, phi_J = first phi with P > 1e-6): mu_f = 1 jams at least 0.03 below
    mu_f = 0 (measured: 0.772 vs 0.824, 0.756 vs 0.826). NOTE: seed 1 at mu_f = 1 creeps (two
    grains sliding at the Coulomb cap, v ~ F/zeta ~ 1e-6) for > 4e5 MD steps near phi = 0.79."""
    from granshear.frictional.protocols import compress, jamming_fraction

    for seed in (0, 2):
        phij = {}
        for mu in (1.0, 0.0):
            with FrictionalSession(frictional_packing(32, 0.75, seed), model=FrictionalModel(mu=mu)) as s:
                lg = compress(s, 0.87, 2e-3, RelaxParams(max_steps=100_000), stop_pressure=1e-6)
            phij[mu] = jamming_fraction(lg)
            assert lg["pressure"][-1] > 1e-6 and np.all(lg["pressure"][:-1] <= 1e-6)
        assert 0.70 < phij[1.0] < phij[0.0] - 0.03 and phij[0.0] < 0.86


def test_pipeline_small_into_store(tmp_path):
    """The whole SM S8 chain at N = 24 (compression from 0.78 to 0.83, 1 cycle of eps_max = 0.01,
    coarse steps, P0 = 0.1) writes a complete 'frictional_aqs' run: AQS log from eps = 0 to 0.02,
    P0 within 10 %, phi_J recorded (measured 0.818)."""
    from granshear.frictional.pipeline import prepare_and_shear
    from granshear.frictional.protocols import LOG_COLUMNS, preset
    from granshear.store import Store

    pr = preset("small", n=24, cycles=1, strain_max=0.01, anneal_step=2e-3, max_strain=0.02, shear_step=2e-3, p0=1e-1,
                fine_step=None, phi_start=0.78, phi_compress=0.83)
    out = prepare_and_shear(pr, seed=0, store=tmp_path / "f.h5", run="fr")
    st = Store(tmp_path / "f.h5", create=False)
    a = st.run_attrs("fr")
    assert a["complete"] and a["kind"] == "frictional_aqs"
    log = st.read_log("fr")
    assert set(LOG_COLUMNS) <= set(log)
    np.testing.assert_allclose(log["strain"], np.linspace(0, 0.02, 11), atol=1e-12)
    assert abs(log["pressure"][0] - 0.1) <= 0.1 * 0.1 + 1e-12
    assert np.all(log["mean_force"][1:] < 5e-9 * (1 + 1e-3))
    assert log["stress"][-1] > log["stress"][0]                     # the packing resists the shear
    assert 0.78 < a["result"]["phi_J"] < 0.83
    assert {"initial", "annealed", "final"} <= set(st.run_packings("fr"))
    assert st.read_run_packing("fr", "final").info["strain"] == pytest.approx(0.02)
    assert out["stages"]["anneal"]["cycle"].max() == 0


def test_cli_registers_frictional():
    import argparse

    from granshear.cli_frictional import add_parsers

    ap = argparse.ArgumentParser()
    add_parsers(ap.add_subparsers(dest="command"))
    args = ap.parse_args(["frictional", "--n", "16", "--set", "mu=0.5", "--seeds", "1", "2"])
    assert args.n == 16 and args.seeds == [1, 2] and callable(args.func)
    with pytest.raises(ValueError, match="--force"):
        args.func(ap.parse_args(["frictional", "--preset", "paper"]))


def test_sessions_share_the_instance_setup(tmp_path):
    """LammpsSession and FrictionalSession open LAMMPS through one helper
    (`LammpsSession._start_instance`): the log goes where asked, the private temporary
    directory (prefix per kind) holds the data file and disappears on close, the diameters are
    a copy."""
    from granshear.lammps_runtime import LammpsSession
    from granshear.packing import random_packing

    fp = frictional_packing(16, 0.80, seed=0)
    for cls, pk, prefix in ((FrictionalSession, fp, "granshear_fric_"),
                            (LammpsSession, random_packing(16, 2, 0.80, seed=0), "granshear_lmp_")):
        log = tmp_path / cls.__name__ / "log.lammps"
        with cls(pk, log=log, workdir=tmp_path) as s:
            tmp = Path(s._tmp.name)
            assert tmp.parent == tmp_path and tmp.name.startswith(prefix) and (tmp / "packing.data").is_file()
            assert s.log_path == log and log.is_file()
            assert s.diameters is not pk.diameters
            np.testing.assert_array_equal(s.diameters, pk.diameters)
            s._evaluate()
            assert s.pressure() > 0 and abs(s.phi() - pk.phi) < 1e-12
        assert not tmp.exists() and s.lmp is None
        assert ("granular" in log.read_text()) == (cls is FrictionalSession)


# ---------------------------------------------------------------------- checkpoints and resume
def test_checkpoint_restores_the_tangential_histories():
    """A LAMMPS restart (`FrictionalSession.checkpoint`) carries the contact histories: AQS
    continued from it equals the uninterrupted AQS to round-off (measured 3e-12 in sigma),
    while a fresh session from the same positions (histories lost) differs at O(1) (measured
    2.1 in sigma at P ~ 15, N = 24)."""
    from granshear.frictional.protocols import aqs

    rp = RelaxParams(max_steps=200_000)
    with FrictionalSession(frictional_packing(24, 0.80, seed=0)) as s:
        s.relax(rp)
        aqs(s, 0.01, 2e-3, rp)
        blob, pk = s.checkpoint(), s.packing()
        p_before = s.pressure()
        ref = aqs(s, 0.02, 2e-3, rp)
    assert pk.info["strain"] == pytest.approx(0.01) and len(blob) > 1000
    with FrictionalSession(pk, restart=blob) as s2:
        assert s2.strain == pytest.approx(0.01)
        s2._evaluate()
        assert s2.pressure() == pytest.approx(p_before, rel=1e-12)
        res = aqs(s2, 0.02, 2e-3, rp)
    np.testing.assert_allclose(res["strain"], ref["strain"], atol=1e-15)
    np.testing.assert_allclose(res["stress"], ref["stress"], rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(res["pressure"], ref["pressure"], rtol=1e-9)
    with FrictionalSession(pk) as s3:
        lost = aqs(s3, 0.02, 2e-3, rp)
    assert np.abs(lost["stress"][1:] - ref["stress"][1:]).max() > 0.1
    bad = Packing(positions=pk.positions + 0.1, diameters=pk.diameters, box=pk.box, tilt=pk.tilt, d=2, info=pk.info)
    with pytest.raises(ValueError, match="different states"):
        FrictionalSession(bad, restart=blob)


class _Kill(Exception):
    pass


def _killer(after):
    seen = []

    def obs(st):
        seen.append(st)
        if after is not None and len(seen) >= after:
            raise _Kill()
    return obs, seen


@pytest.mark.parametrize("kill_at", ["anneal", "aqs"])
def test_killed_pipeline_resumes_to_the_same_curve(tmp_path, kill_at):
    """N = 16 at P0 = 1 (stays jammed: an unjammed state is fixed only to the force tolerance),
    2 cycles, 12 AQS steps (fine 1e-3 steps to 0.004, then 2e-3). A run killed in
    the second annealing cycle (or after 7 AQS steps, checkpoints every 3) and restarted on the
    same store skips the finished stages (the observers see only the steps it computes) and
    ends with the uninterrupted run's curve: strains exactly, stress and pressure within 1e-9
    relative."""
    from granshear.frictional.pipeline import prepare_and_shear
    from granshear.frictional.protocols import preset
    from granshear.store import Store

    pr = preset("small", n=16, cycles=2, strain_max=0.004, anneal_step=2e-3, max_strain=0.02, shear_step=2e-3,
                fine_step=1e-3, fine_strain=0.004, p0=1.0, dphi=5e-3, decompress_dphi=2e-3,
                relax=RelaxParams(max_steps=200_000))
    np.testing.assert_allclose(pr.aqs_strains(), [0, 1e-3, 2e-3, 3e-3, 4e-3, 6e-3, 8e-3, 0.01, 0.012, 0.014,
                                                  0.016, 0.018, 0.02], atol=1e-15)
    obs, seen = _killer(None)
    ref = prepare_and_shear(pr, seed=3, store=tmp_path / "ref.h5", run="r", observers=[obs])
    n_comp, n_cyc = len(ref["stages"]["compress"]["step"]) - 1, 8   # observers: not the initial relaxation
    assert len(seen) == n_comp + 2 * n_cyc + 12 and ref["resumed_from"] is None
    path = tmp_path / "k.h5"
    after = n_comp + n_cyc + 3 if kill_at == "anneal" else n_comp + 2 * n_cyc + 7
    obs, seen = _killer(after)
    with pytest.raises(_Kill):
        prepare_and_shear(pr, seed=3, store=path, run="r", observers=[obs], checkpoint_every=3)
    a = Store(path).run_attrs("r")
    assert not a["complete"]
    obs2, seen2 = _killer(None)
    out = prepare_and_shear(pr, seed=3, store=path, run="r", observers=[obs2], checkpoint_every=3)
    if kill_at == "anneal":   # restarts at the second cycle
        assert out["resumed_from"]["stage"] == 1 and len(seen2) == n_cyc + 12
    else:                     # checkpoints after rows 0-3 and 4-6: restarts at AQS step 7
        assert out["resumed_from"] == dict(stage=4, aqs_step=6) and len(seen2) == 12 - 6
    log, lr = Store(path).read_log("r"), ref["log"]
    np.testing.assert_allclose(log["strain"], lr["strain"], atol=1e-15)
    np.testing.assert_allclose(log["stress"], lr["stress"], rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(log["pressure"], lr["pressure"], rtol=1e-9)
    assert log["pressure"].min() > 0.1                                   # jammed throughout
    np.testing.assert_allclose(out["stages"]["anneal"]["stress"], ref["stages"]["anneal"]["stress"], rtol=1e-9,
                               atol=1e-10)
    assert out["result"]["phi_J"] == ref["result"]["phi_J"] and Store(path).run_attrs("r")["complete"]
    again = prepare_and_shear(pr, seed=3, store=path, run="r", observers=[obs2])   # complete: as stored
    assert len(seen2) == (n_cyc + 12 if kill_at == "anneal" else 6)
    np.testing.assert_array_equal(again["log"]["stress"], log["stress"])
    with pytest.raises(ValueError, match="other parameters"):
        prepare_and_shear(preset("small", n=16, cycles=3), seed=3, store=path, run="r")


def test_set_friction_changes_the_cap_and_keeps_the_history():
    """set_friction(mu) re-issues pair_coeff: a sticking contact (u^t from 50 spun steps, F^t
    below both caps) keeps F^t (history kept); lowering mu below |F^t|/|F^n| caps it at the new
    mu |F^n| (LAMMPS shortens the spring); mu = 0 leaves the normal force only."""
    xk, xl = np.array([4.0, 5.0]), np.array([4.85, 5.0])
    with _pair(xk, xl) as s:
        s.command("timestep 0.02")
        _state(s, 2, (0.0, 0.0), 0.05)
        for _ in range(50):
            s.command("run 1 post no")
        s.command("set atom 2 omega 0.0 0.0 0.0")
        s.command("run 0 post no")
        f1 = s.forces()[0].copy()
        fn = 1e3 * (0.5 * (DL + DS) - 0.85)
        assert f1[0] == pytest.approx(-fn, rel=1e-12) and 0.05 * fn < abs(f1[1]) < 0.5 * fn
        s.set_friction(0.8)
        s.command("run 0 post no")
        np.testing.assert_allclose(s.forces()[0], f1, rtol=1e-12)
        s.set_friction(0.02)
        s.command("run 0 post no")
        assert abs(s.forces()[0][1]) == pytest.approx(0.02 * fn, rel=1e-12) and s.model.mu == 0.02
        s.set_friction(0.0)
        s.command("run 0 post no")
        np.testing.assert_allclose(s.forces()[0], [-fn, 0.0], atol=1e-12)
