"""minimizer="fire-plbfgs-unjammed" (granshear.minimizers.SwitchParams, relax_switch): the paper's
FIRE, bit for bit, on every step whose last minimum is jammed (the unjamming step included);
plbfgs, converged to the paper's criterion, on the steps of an unjammed stretch; the branch named
in the result; the start-state rule and why it almost never fires near jamming; bad parameters;
failures that raise; a stored run that resumes bit for bit and refuses another threshold.

Packings: N = 64 and 96, 3D, quenched to P0 = 1e-2 with the paper's protocol (a coarse jamming
search, ~1 s each). Measured when this was written: the N = 64 one stays jammed over 8 AQS steps of
1e-4 (E/N 2.4e-7 -> 1.8e-6), the N = 96 one unjams at step 3 (E/N 3.2e-7 -> 1.8e-25) and stays
unjammed; FIRE then needs 3 000-10 000 iterations per step, plbfgs 25-60.
"""
import math
from dataclasses import asdict

import numpy as np
import pytest

from granshear import shear
from granshear.lammps_runtime import FireParams, LammpsSession, NotConvergedError
from granshear.minimizers import (MINIMIZERS, SWITCH_TAG, PlbfgsParams, SwitchParams, _start_energy, note_minimum,
                                  relax, relax_switch, resolve_minimizer, stored_minimizer, switch_branch)
from granshear.packing import random_packing
from granshear.quench import quench
from granshear.shear.path import apply_strain

NAME = "fire-plbfgs-unjammed"
E_JAM = 1e-13
STEP = 1e-4


@pytest.fixture(scope="module")
def packings():
    """(jammed, unjamming): quenched to P0 = 1e-2, N = 64 seed 0 and N = 96 seed 0."""
    kw = dict(dphi0=1e-3, dphi_min=1e-5)
    jammed = quench(random_packing(64, 3, 0.62, seed=0), 1e-2, **kw)
    unjamming = quench(random_packing(96, 3, 0.62, seed=0), 1e-2, **kw)
    for q in (jammed, unjamming):
        assert q.converged and 0.9e-2 < q.pressure < 1.1e-2
    return jammed.packing, unjamming.packing


@pytest.fixture(scope="module")
def fire_curves(packings):
    """The paper's FIRE on both packings: 8 steps (jammed), 12 steps (unjamming)."""
    jammed, unjamming = packings
    return shear.aqs(jammed, 8 * STEP, STEP).log, shear.aqs(unjamming, 12 * STEP, STEP).log


class _Recorder:
    """Wraps granshear.shear.step.relax: every step's MinimizeResult."""

    def __init__(self, monkeypatch):
        import granshear.shear.step as step_mod

        self.results = []
        orig = step_mod.relax

        def relax_(*a, **kw):
            r = orig(*a, **kw)
            self.results.append(r)
            return r

        monkeypatch.setattr(step_mod, "relax", relax_)

    def branches(self):
        return [switch_branch(r) for r in self.results]


def _assert_same_rows(a, b, rows=slice(None)):
    for col in a:
        if col != "wall_time":
            np.testing.assert_array_equal(np.asarray(b[col])[rows], np.asarray(a[col])[rows], err_msg=col)


# ---------------------------------------------------------------------- the name and its parameters
def test_the_name_resolves_to_switch_params_that_store_and_resolve_back():
    p = resolve_minimizer(NAME)
    assert type(p) is SwitchParams and isinstance(p, PlbfgsParams) and isinstance(p, FireParams)
    assert p.unjammed_energy == 1e-13 and p.unjammed_from == "last_minimum"   # the paper's threshold
    assert p.fire() == FireParams()                    # its FIRE branch: exactly the paper's settings
    q = resolve_minimizer(NAME, unjammed_energy=1e-12, plbfgs_memory=20)
    assert resolve_minimizer(asdict(q)) == q and type(resolve_minimizer(asdict(q))) is SwitchParams
    assert stored_minimizer(asdict(q)) == asdict(q)
    assert type(resolve_minimizer(asdict(resolve_minimizer("plbfgs")))) is PlbfgsParams   # plbfgs stays plbfgs
    assert NAME in MINIMIZERS
    # the scenes' aqs_minimizer takes it; its cost factor is FIRE's until measured
    from granshear import pipeline as pl
    from granshear.workflow import RULES

    assert RULES["aqs_minimizer"][0](NAME)
    for p0 in (1e-2, 10.0):
        assert pl.aqs_seconds_per_step(1000, p0, STEP, NAME) == pl.aqs_seconds_per_step(1000, p0, STEP)


@pytest.mark.parametrize("bad,match", [
    (dict(unjammed_energy=0.0), "unjammed_energy must be a finite number > 0"),
    (dict(unjammed_energy=-1e-13), "unjammed_energy must be a finite number > 0"),
    (dict(unjammed_energy=float("nan")), "unjammed_energy must be a finite number > 0"),
    (dict(unjammed_energy=float("inf")), "unjammed_energy must be a finite number > 0"),
    (dict(unjammed_energy=True), "unjammed_energy must be a finite number > 0"),
    (dict(unjammed_energy="1e-13"), "unjammed_energy must be a finite number > 0"),
    (dict(unjammed_from="previous"), r"unjammed_from must be one of \['last_minimum', 'start'\]"),
    (dict(plbfgs_memory=0), "plbfgs_memory"),
    (dict(plbfgs_grow=0.5), "plbfgs_grow"),
    (dict(min_style="cg"), "min_style"),
    (dict(tol=-1.0), "tol"),
])
def test_bad_parameters_name_the_parameter_and_its_range(bad, match, packings):
    with pytest.raises(ValueError, match=match):
        resolve_minimizer(NAME, **bad)
    with pytest.raises(ValueError, match=match):          # before any work
        shear.aqs(packings[0], 2 * STEP, STEP, minimizer=NAME, **bad)
    s = LammpsSession(packings[0])
    x = s.positions()
    with pytest.raises(ValueError, match=match):          # relax validates before it touches the session
        relax_switch(s, SwitchParams(**bad))
    np.testing.assert_array_equal(s.positions(), x)
    s.close()


def test_its_parameters_belong_to_it_alone():
    for other in ("fire", "plbfgs", "newton"):
        with pytest.raises(TypeError, match=f"'unjammed_energy' belongs to minimizer='{NAME}'"):
            resolve_minimizer(other, unjammed_energy=1e-13)
    with pytest.raises(TypeError, match=f"'plbfgs_memory' belongs to minimizer='plbfgs' or '{NAME}'"):
        resolve_minimizer("fire", plbfgs_memory=20)


# ---------------------------------------------------------------------- (1) jammed: FIRE bit for bit
@pytest.mark.parametrize("rule", ["last_minimum", "start"])
def test_jammed_aqs_steps_are_the_papers_fire_bit_for_bit(rule, packings, fire_curves, monkeypatch):
    jammed, _ = packings
    ref = fire_curves[0]
    assert np.all(ref["energy"] > 1e-8) and np.all(ref["mean_force"][1:] < 1e-11)   # jammed all along
    rec = _Recorder(monkeypatch)
    b = shear.aqs(jammed, 8 * STEP, STEP, minimizer=NAME, unjammed_from=rule)
    assert rec.branches() == ["fire"] * 8
    _assert_same_rows(ref, b.log)                                   # every column, every bit
    np.testing.assert_array_equal(b.packing.positions, shear.aqs(jammed, 8 * STEP, STEP).packing.positions)
    assert all(r.stop_reason == "force tolerance" for r in rec.results)       # LAMMPS' FIRE stopped them
    what = "last minimum's E/N" if rule == "last_minimum" else "start E/N"
    for r, e_prev in zip(rec.results, ref["energy"][:-1]):
        assert r.message.startswith(f"{SWITCH_TAG}fire: {what} ") and " >= unjammed_energy 1.0e-13" in r.message
        if rule == "last_minimum":    # the deciding energy is the previous row's (LAMMPS', noted by the run)
            assert f"{what} {e_prev:.3e}" in r.message


def test_the_unjamming_step_is_fires_and_the_unjammed_stretch_plbfgs(packings, fire_curves, monkeypatch):
    """From the N = 96 packing: steps 1-3 (the third unjams it) start from jammed minima: FIRE's
    rows, bit for bit; every later step starts from an unjammed minimum (E/N < 1e-13): plbfgs, to
    the paper's criterion, at a zero-energy state, with a small fraction of FIRE's iterations."""
    _, unjamming = packings
    a = fire_curves[1]
    k_unjam = int(np.argmax(a["energy"] < E_JAM))
    assert k_unjam == 3 and np.all(a["energy"][:3] > 1e-8) and np.all(a["energy"][3:] < E_JAM)
    rec = _Recorder(monkeypatch)
    b = shear.aqs(unjamming, 12 * STEP, STEP, minimizer=NAME).log
    br = rec.branches()
    # the rule, step by step: plbfgs exactly where the previous row (the last minimum) is unjammed
    assert br == ["plbfgs" if e < E_JAM else "fire" for e in b["energy"][:-1]]
    assert br == ["fire"] * 3 + ["plbfgs"] * 9
    _assert_same_rows(a, b, slice(0, k_unjam + 1))                  # up to the unjamming step: FIRE's
    pl = [r for r in rec.results if switch_branch(r) == "plbfgs"]
    assert all(r.stop_reason == "plbfgs" for r in pl)                # L-BFGS itself finished, no fallback
    assert all("preconditioned L-BFGS" in r.message and "last minimum's E/N" in r.message for r in pl)
    u = slice(k_unjam + 1, None)
    assert np.all(b["mean_force"][u] < 1e-11)                        # the paper's criterion, LAMMPS' forces
    assert np.all(b["energy"][u] < E_JAM) and np.all(np.abs(b["pressure"][u]) < 1e-9)
    assert np.all(np.abs(b["stress"][u]) < 1e-9)                    # zero-energy states, as FIRE's
    assert np.all(np.abs(a["pressure"][u]) < 1e-9)
    assert b["iterations"][u].sum() * 20 < a["iterations"][u].sum()  # measured: ~150x fewer


def test_the_start_rule_sees_the_affine_overlaps_and_fires_below_them(packings, fire_curves):
    """Why the default decides by the last minimum: an AQS step of 1e-4 from an unjammed minimum
    makes overlaps of ~1e-5 D, E/N ~ 1e-7 >> 1e-13, so by the state handed in the step counts as
    jammed (FIRE); a step of 1e-8 gives E/N ~ 1e-15 with forces far above tol, and plbfgs runs."""
    _, unjamming = packings
    un = shear.aqs(unjamming, 5 * STEP, STEP).packing                # FIRE's unjammed minimum at 5e-4
    s = LammpsSession(un)
    assert s.observables()["energy_per_particle"] < E_JAM
    start = resolve_minimizer(NAME, unjammed_from="start")
    eps = 5 * STEP
    apply_strain(s, eps, eps + STEP)
    e_model = _start_energy(s, 0.1)
    e_lammps = s.observables()["energy_per_particle"]
    assert e_model == pytest.approx(e_lammps, rel=1e-9) and e_model > 1e-9      # 4 decades above 1e-13
    r = relax(s, start)
    assert switch_branch(r) == "fire" and f"start E/N {e_model:.3e} >= unjammed_energy" in r.message
    assert r.converged and s.mean_force() < 1e-11 and s.energy_per_particle() < E_JAM
    eps += STEP
    apply_strain(s, eps, eps + 1e-8)                                  # a tiny step: E/N below the threshold
    e_model = _start_energy(s, 0.1)
    obs = s.observables()
    assert e_model == pytest.approx(obs["energy_per_particle"], rel=1e-9) and 0 < e_model < E_JAM
    assert obs["mean_force"] > 100 * start.tol                       # still a real minimisation
    r = relax(s, start)
    assert switch_branch(r) == "plbfgs" and r.stop_reason == "plbfgs" and r.status == "converged"
    assert s.mean_force() < 1e-11 and r.mean_force == pytest.approx(s.mean_force())
    s.close()


def test_memory_is_of_the_last_minimum_only(packings):
    """The last minimum decides only while the state is an affine image of it: a session whose
    positions changed otherwise is decided by its own (start) E/N."""
    jammed, _ = packings
    s = LammpsSession(jammed)
    note_minimum(s, 0.0)                 # (a false note: "unjammed"; the next step obeys it ...)
    apply_strain(s, 0.0, STEP)
    r = relax(s, resolve_minimizer(NAME))
    assert switch_branch(r) == "plbfgs" and "last minimum's E/N 0.000e+00" in r.message
    note_minimum(s, 0.0)                 # (... but not once the positions moved)
    x = s.positions()
    x[0, 0] += 1e-6
    s.set_positions(x)
    apply_strain(s, STEP, 2 * STEP)
    r = relax(s, resolve_minimizer(NAME))
    assert switch_branch(r) == "fire" and "start E/N" in r.message and r.converged
    s.close()


# ---------------------------------------------------------------------- failures
def test_failures_raise_or_fall_back_to_fire_and_say_so(packings, fire_curves):
    jammed, unjamming = packings
    s = LammpsSession(jammed)
    apply_strain(s, 0.0, STEP)
    with pytest.raises(NotConvergedError):            # the FIRE branch: never an unconverged state
        relax(s, resolve_minimizer(NAME, maxiter=5, restarts=0))
    s.close()
    un = shear.aqs(unjamming, 5 * STEP, STEP).packing
    e_un = fire_curves[1]["energy"][5]

    def strained():
        s = LammpsSession(un)
        note_minimum(s, e_un)
        apply_strain(s, 5 * STEP, 6 * STEP)
        return s

    s = strained()
    with pytest.raises(NotConvergedError):            # plbfgs out of budget, then FIRE out of budget
        relax(s, resolve_minimizer(NAME, plbfgs_maxiter=1, maxiter=5, restarts=0))
    s.close()

    def failing(model, x, **kw):
        from granshear import newton as nw
        return nw.NewtonOutcome(x + 0.01, False, 3, 3, 1, "forced failure", 1.0, 0.0)

    s = strained()
    r = relax_switch(s, resolve_minimizer(NAME), _minimize=failing)
    assert switch_branch(r) == "plbfgs" and r.stop_reason != "plbfgs"
    assert "forced failure" in r.message and "the paper's FIRE from the start state" in r.message
    assert r.converged and s.mean_force() < 1e-11
    s.close()


# ---------------------------------------------------------------------- (4) stored runs
class _Killed(Exception):
    pass


def test_a_stored_switch_run_resumes_bit_for_bit_and_refuses_another_threshold(tmp_path, packings, monkeypatch):
    """Interrupted after step 7 (checkpoints every 5 steps), resumed: the uninterrupted curve bit
    for bit, through FIRE and plbfgs steps; the first step after the checkpoint (a fresh LAMMPS
    instance) is decided by the checkpoint's minimum as in the uninterrupted run. Another
    unjammed_energy or unjammed_from, or plain plbfgs, is another protocol: refused, named."""
    import granshear.shear.runner as runner
    from granshear.store import Store

    _, unjamming = packings
    kw = dict(minimizer=NAME, flush_every=5)
    rec = _Recorder(monkeypatch)
    ref = shear.aqs(unjamming, 12 * STEP, STEP, **kw).log
    assert rec.branches() == ["fire"] * 3 + ["plbfgs"] * 9       # step 6 (after the checkpoint) too
    st = Store(tmp_path / "a.h5")
    orig = runner.shear_step

    def dying(session, a, b, params, index, *args, **kws):
        if index == 8:
            raise _Killed()
        return orig(session, a, b, params, index, *args, **kws)

    monkeypatch.setattr(runner, "shear_step", dying)
    with pytest.raises(_Killed):
        shear.aqs(unjamming, 12 * STEP, STEP, store=st, run="r", flush_seconds=1e-9, **kw)
    monkeypatch.setattr(runner, "shear_step", orig)
    assert not st.run_attrs("r").get("complete")
    stored = st.run_attrs("r")["params"]["minimizer"]
    assert stored["unjammed_energy"] == 1e-13 and stored["unjammed_from"] == "last_minimum"
    assert resolve_minimizer(stored) == resolve_minimizer(NAME)
    n_before = len(rec.results)
    log = shear.aqs(unjamming, 12 * STEP, STEP, store=st, run="r", resume=True, **kw).log
    assert st.run_attrs("r")["complete"]
    assert len(rec.results) - n_before == 12 - 5           # from the checkpoint at step 5
    assert [switch_branch(r) for r in rec.results[n_before:]] == ["plbfgs"] * 7
    _assert_same_rows(ref, log)
    assert np.all(log["mean_force"][1:] < 1e-11)
    for other, match in ((dict(unjammed_energy=1e-12), "unjammed_energy: stored 1e-13, requested 1e-12"),
                         (dict(unjammed_from="start"), "unjammed_from: stored 'last_minimum', requested 'start'"),
                         (dict(minimizer="plbfgs"), "unjammed_energy: stored 1e-13, requested None")):
        with pytest.raises(ValueError, match=match):
            shear.aqs(unjamming, 12 * STEP, STEP, store=st, run="r", resume=True, **{**kw, **other})
    assert math.isfinite(float(log["stress"][-1]))


def test_adaptive_steps_decide_every_trial_by_the_minimum_it_starts_from(packings, monkeypatch):
    """With event-resolved steps a rejected trial puts the accepted minimum back
    (`session.load`); the run notes it, so every trial is decided by the minimum it starts from
    (never by the start-state fallback), and FIRE's adaptive curve is kept up to the unjamming."""
    _, unjamming = packings
    kw = dict(max_step=4 * STEP)
    a = shear.aqs(unjamming, 12 * STEP, STEP, **kw).log
    rec = _Recorder(monkeypatch)
    b = shear.aqs(unjamming, 12 * STEP, STEP, minimizer=NAME, **kw).log
    assert len(rec.results) > len(b["step"]) - 1                     # trials were rejected
    assert all("last minimum's E/N" in r.message for r in rec.results)
    k = int(np.argmax(b["energy"] < E_JAM))
    assert k >= 1 and np.all(b["energy"][k:] < E_JAM) and np.all(b["mean_force"][1:] < 1e-11)
    _assert_same_rows(a, b, slice(0, k + 1))
    assert "plbfgs" in [switch_branch(r) for r in rec.results]
