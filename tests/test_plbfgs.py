"""minimizer="plbfgs" (granshear.plbfgs, granshear.minimizers.relax_plbfgs): the preconditioner,
the line search below the energy's precision, the same minimum as the paper's FIRE (2D, 3D,
rattlers, AQS steps, just before a plastic event), unjammed packings, and failures that fall back
to FIRE and say so."""
from dataclasses import asdict

import numpy as np
import pytest
import scipy.sparse.linalg as spla

from granshear import newton as nw
from granshear import plbfgs as pl
from granshear.contacts import find_contacts, rattlers
from granshear.lammps_runtime import FireParams, LammpsSession
from granshear.minimizers import MINIMIZERS, PlbfgsParams, relax, relax_plbfgs, resolve_minimizer
from granshear.packing import random_packing
from test_minimizers import (_assert_minimum_not_saddle, _assert_same_minimum_as_fire, _cell, _jammed,
                             _one_step_before_a_plastic_event, _same_minimum, _strain)


# ---------------------------------------------------------------------- the switch
def test_plbfgs_resolves_and_stored_params_resume():
    p = resolve_minimizer("plbfgs", plbfgs_grow=2e-3)
    assert isinstance(p, PlbfgsParams) and isinstance(p, FireParams) and p.plbfgs_grow == 2e-3
    assert resolve_minimizer(asdict(p)) == p and type(resolve_minimizer(asdict(p))) is PlbfgsParams
    assert "plbfgs" in MINIMIZERS
    assert type(p.fire()) is FireParams and p.fire().tol == p.tol


@pytest.mark.parametrize("bad,match", [(dict(plbfgs_mu=0.0), "plbfgs_mu"), (dict(plbfgs_mu=float("inf")), "plbfgs_mu"),
                                       (dict(plbfgs_grow=-1e-3), "plbfgs_grow"), (dict(plbfgs_grow=0.5), "plbfgs_grow"),
                                       (dict(plbfgs_memory=0), "plbfgs_memory"), (dict(plbfgs_maxiter=2.5), "plbfgs_maxiter"),
                                       (dict(min_style="cg"), "min_style")])
def test_bad_plbfgs_params_name_the_parameter_and_range(bad, match):
    with pytest.raises(ValueError, match=match):
        resolve_minimizer("plbfgs", **bad)


# ---------------------------------------------------------------------- the pieces
def test_preconditioner_is_the_gauss_newton_hessian_of_the_near_pairs_plus_the_shift():
    s = _jammed(48, 3, 0.70)
    _strain(s, 1e-3)
    x = s.positions()
    m = nw.ContactModel(s.diameters, _cell(s))
    _, _, c = m.evaluate(x)
    P0 = pl.preconditioner(m, x, mu=1e-3, grow=0.0).toarray()
    G = m.hessian(c, gauss_newton=True).toarray()
    assert np.allclose(P0, G + 1e-3 * m.k_v * np.eye(G.shape[0]), atol=1e-9)
    assert np.linalg.eigvalsh(P0).min() == pytest.approx(1e-3 * m.k_v, rel=1e-6)   # PD by the shift
    P1 = pl.preconditioner(m, x, mu=1e-3, grow=0.05).toarray()
    assert np.count_nonzero(P1) > np.count_nonzero(P0)                              # near pairs added
    with pytest.raises(ValueError, match="grow"):
        pl.preconditioner(m, x, mu=1e-3, grow=m.skin)
    with pytest.raises(ValueError, match="mu"):
        pl.preconditioner(m, x, mu=-1.0, grow=0.0)
    s.close()


@pytest.mark.parametrize("d,phi", [(2, 0.88), (3, 0.70)])
def test_numba_energy_forces_match_the_contact_model_and_lammps(d, phi):
    s = _jammed(48, d, phi)
    _strain(s, 0.013)
    x = s.positions()
    m = nw.ContactModel(s.diameters, _cell(s))
    U, F, _ = m.evaluate(x)
    U2, F2 = m.energy_forces(x)
    assert U2 == pytest.approx(U, rel=1e-12), (U2, U)
    assert np.abs(F2 - F).max() < 1e-13 * np.abs(F).max(), np.abs(F2 - F).max()
    assert np.allclose(F2, s.forces(), atol=1e-10)
    s.close()


def test_line_search_works_below_the_energy_precision():
    """Near a minimum U cannot resolve the decrease (relative changes < 1e-16): the line search
    must still find the step from phi' alone, and refuse an ascent direction."""
    s = _jammed(48, 3, 0.70)
    m = nw.ContactModel(s.diameters, _cell(s))
    x = s.positions()
    U, F = m.energy_forces(x)
    p = 1e-9 * F / np.abs(F).max()          # a tiny descent step: U + 1e-9 |F| dx is not resolved
    got = pl.gradient_line_search(m, x, p, U, F, max_move=0.05)
    assert got is not None and got[0] > 0
    assert pl.gradient_line_search(m, x, -p, U, F, max_move=0.05) is None   # not a descent direction
    s.close()


@pytest.mark.parametrize("d,phi", [(2, 0.88), (3, 0.70)])
def test_both_factorisations_solve_with_p_and_reach_the_same_minimum(d, phi):
    """CHOLMOD (the default) and SuperLU solve P z = b alike, and L-BFGS reaches the same
    minimum with either from the same strained start (they change rounding, not the basin
    here: no plastic event in this step)."""
    s = _jammed(64, d, phi, seed=2)
    _strain(s, 1e-3)
    x = s.positions()
    m = nw.ContactModel(s.diameters, _cell(s))
    P = pl.preconditioner(m, x, mu=1e-3, grow=1e-3)
    b = np.random.default_rng(0).normal(size=P.shape[0])
    zs = {k: pl.factorize(P, k).solve(b) for k in pl.SOLVERS}
    exact = spla.spsolve(P, b)
    for k, z in zs.items():
        assert np.abs(z - exact).max() < 1e-10 * np.abs(exact).max(), k
    traces = {k: [] for k in pl.SOLVERS}
    outs = {k: pl.plbfgs_minimize(nw.ContactModel(s.diameters, _cell(s)), x, ftol=5e-12, solver=k, trace=traces[k])
            for k in pl.SOLVERS}
    assert all(o.converged for o in outs.values()), {k: o.reason for k, o in outs.items()}
    for k, o in outs.items():     # the trace: the mean force of every iterate, the last below ftol
        assert len(traces[k]) == o.iterations + 1 and traces[k][-1] == o.mean_force < 5e-12 < traces[k][0]
    a, c = outs["cholmod"], outs["superlu"]
    _, _, ca = m.evaluate(a.x)
    nr = ~rattlers(ca, d)
    dx = (a.x - c.x)[nr]
    assert np.abs(dx - dx.mean(0)).max() < 1e-8
    with pytest.raises(ValueError, match="solver must be one of"):
        pl.plbfgs_minimize(m, x, ftol=5e-12, solver="umfpack")
    with pytest.raises(ValueError, match="plbfgs_solver must be one of"):
        resolve_minimizer("plbfgs", plbfgs_solver="umfpack")
    # a factorisation handed on from a call with the other solver is not reused
    o = pl.plbfgs_minimize(m, x, ftol=5e-12, solver="superlu", refresh=200, precond=a.precond)
    assert o.factorizations >= 1 and o.precond[0].solver == "superlu"
    o = pl.plbfgs_minimize(m, a.x, ftol=5e-12, solver="cholmod", refresh=200, precond=a.precond)
    assert o.factorizations == 0 and o.converged     # same solver, young enough: reused
    s.close()


def test_a_plbfgs_run_stored_before_the_solver_switch_resumes_only_with_superlu(tmp_path):
    """Runs stored before ``plbfgs_solver`` existed were made with SuperLU: their stored dict
    resolves to it, they resume with plbfgs_solver="superlu", and a resume with the new default
    is refused naming the parameter (not silently continued with another factorisation)."""
    import h5py
    import json

    from granshear.minimizers import stored_minimizer
    from granshear.shear import aqs
    from granshear.store import Store

    d = asdict(resolve_minimizer("plbfgs"))
    d.pop("plbfgs_solver")
    assert stored_minimizer(d)["plbfgs_solver"] == "superlu" and resolve_minimizer(d).plbfgs_solver == "superlu"
    assert "plbfgs_solver" not in stored_minimizer(asdict(FireParams()))
    s = _jammed(32, 2, 0.86, seed=4)
    p = s.packing()
    s.close()
    st = Store(tmp_path / "a.h5")
    a = aqs(p, 3e-3, 1e-3, minimizer="plbfgs", plbfgs_solver="superlu", store=st, run="r")
    with h5py.File(st.path, "a") as f:      # as a run stored before the switch: no plbfgs_solver
        attrs = json.loads(f["runs/r"].attrs["params"])
        del attrs["minimizer"]["plbfgs_solver"]
        f["runs/r"].attrs["params"] = json.dumps(attrs)
    b = aqs(p, 3e-3, 1e-3, minimizer="plbfgs", plbfgs_solver="superlu", store=st, run="r", resume=True)
    np.testing.assert_array_equal(b.stress, a.stress)
    with pytest.raises(ValueError, match="plbfgs_solver: stored 'superlu', requested 'cholmod'"):
        aqs(p, 3e-3, 1e-3, minimizer="plbfgs", store=st, run="r", resume=True)


# ---------------------------------------------------------------------- same minimum as FIRE
@pytest.mark.parametrize("d,phi", [(2, 0.86), (3, 0.67)])
def test_plbfgs_and_fire_reach_the_same_minima_over_aqs_steps(d, phi):
    s = _jammed(64, d, phi, seed=1)
    pf, pp = resolve_minimizer("fire"), resolve_minimizer("plbfgs")
    n_own = 0
    for step in range(4):
        _strain(s, 1e-3)
        rf, rp, a = _assert_same_minimum_as_fire(s, pf, pp, step)
        n_own += rp.stop_reason == "plbfgs"
        assert rp.evaluations < rf.evaluations                      # the point of it
        s.set_positions(a.positions)                                # the chain follows FIRE
    assert n_own == 4
    s.close()


def test_packing_with_rattlers_reaches_the_same_minimum():
    s = _jammed(80, 3, 0.655, seed=3)
    assert rattlers(find_contacts(s.packing()), 3).sum() > 0
    _strain(s, 2e-3)
    x_aff = s.positions()
    relax(s, resolve_minimizer("fire"))
    a = s.packing()
    s.set_positions(x_aff)
    r = relax(s, resolve_minimizer("plbfgs"))
    dx, same_net = _same_minimum(a, s.packing())
    assert r.converged and r.stop_reason == "plbfgs" and s.mean_force() < 1e-11 and dx < 1e-8 and same_net, r.message
    s.close()


def test_before_a_plastic_event_plbfgs_returns_a_minimum_not_a_saddle():
    """From the last state before a stress drop (found with FIRE), one more step: plbfgs must
    return a state that LAMMPS certifies and whose non-rattler Hessian is positive semi-definite."""
    s = _one_step_before_a_plastic_event()
    r = relax(s, resolve_minimizer("plbfgs"))
    assert r.converged
    _assert_minimum_not_saddle(s)
    s.close()


# ---------------------------------------------------------------------- unjammed, failures
def test_unjammed_packing_reaches_zero_energy_and_honours_the_early_stop():
    s = LammpsSession(random_packing(40, 3, 0.40, seed=2))
    r = relax(s, resolve_minimizer("plbfgs"))
    assert r.converged and s.mean_force() < 1e-11 and s.energy_per_particle() < 1e-20
    s2 = LammpsSession(random_packing(40, 3, 0.40, seed=2))
    r2 = relax(s2, resolve_minimizer("plbfgs"), halt_energy_per_particle=1e-13)
    assert r2.status in ("halted_low_energy", "converged") and s2.energy_per_particle() < 1e-13
    assert r2.evaluations <= r.evaluations
    # the early stop itself: E/N below the threshold ends it before the forces are converged
    x = LammpsSession(random_packing(40, 3, 0.40, seed=2))
    m = nw.ContactModel(x.diameters, _cell(x))
    out = pl.plbfgs_minimize(m, x.positions(), 5e-12, halt_energy=1e-8)
    U, F = m.energy_forces(out.x)
    assert out.converged and out.reason == "halted_low_energy" and U / 40 < 1e-8 and out.mean_force > 5e-12
    x.close()
    s.close()
    s2.close()


def test_failures_fall_back_to_the_papers_fire_from_the_start_state_and_say_so():
    def failing(model, x, **kw):
        return nw.NewtonOutcome(x + 0.01, False, 3, 3, 1, "forced failure", 1.0, 0.0)   # a moved state

    def raising(model, x, **kw):
        raise spla.MatrixRankWarning("forced")

    s = _jammed(48, 3, 0.70, seed=5)
    _strain(s, 1e-3)
    x_aff = s.positions()
    relax(s, resolve_minimizer("fire"))
    ref = s.packing()
    for fake, word in ((failing, "forced failure"), (raising, "raised MatrixRankWarning")):
        s.set_positions(x_aff)
        r = relax_plbfgs(s, resolve_minimizer("plbfgs"), _minimize=fake)
        assert r.converged and s.mean_force() < 1e-11
        assert word in r.message and "FIRE from the start state" in r.message and r.stop_reason != "plbfgs"
        dx, same = _same_minimum(ref, s.packing())       # exactly FIRE's minimum from x_aff
        assert dx < 1e-12 and same
    # refreshing the preconditioner often changes the path, not the minimum
    s.set_positions(x_aff)
    out = pl.plbfgs_minimize(nw.ContactModel(s.diameters, _cell(s)), x_aff, 5e-12, refresh=3)
    assert out.converged and out.factorizations > 1
    s.set_positions(out.x - (out.x - x_aff).mean(0))
    dx, same = _same_minimum(ref, s.packing())
    assert dx < 1e-8 and same and s.mean_force() < 1e-11
    # a real budget failure: 2 iterations cannot reach 1e-11
    s.set_positions(x_aff)
    r = relax(s, resolve_minimizer("plbfgs", plbfgs_maxiter=2))
    assert r.converged and "max_iter 2 reached" in r.message and r.stop_reason != "plbfgs"
    s.close()


def test_model_says_converged_but_lammps_disagrees_then_fire_finishes():
    def lying(model, x, **kw):
        return nw.NewtonOutcome(x, True, 1, 1, 1, "converged", 0.0, 0.0)   # the affine state is no minimum

    s = _jammed(48, 3, 0.70, seed=5)
    _strain(s, 1e-3)
    r = relax_plbfgs(s, resolve_minimizer("plbfgs"), _minimize=lying)
    assert r.converged and s.mean_force() < 1e-11
    assert "LAMMPS measured" in r.message and "FIRE finishes" in r.message
    s.close()


def test_aqs_through_the_switch_gives_the_fire_curve():
    from granshear.shear import aqs

    s = _jammed(48, 2, 0.86, seed=6)
    p = s.packing()
    s.close()
    a = aqs(p, 5e-3, 1e-3)
    b = aqs(p, 5e-3, 1e-3, minimizer="plbfgs")
    mp = b.params["minimizer"]
    assert mp["plbfgs_grow"] == 1e-3 and mp["plbfgs_memory"] == 50 and mp["plbfgs_solver"] == "cholmod"
    assert np.allclose(b.stress, a.stress, rtol=0, atol=1e-8 * float(np.max(a.pressure)))
    assert np.allclose(b.pressure, a.pressure, rtol=1e-8)


def test_fire_first_keeps_fires_minimum_within_its_budget_and_hands_over_beyond_it():
    s = _jammed(48, 3, 0.70, seed=5)
    _strain(s, 1e-3)
    x_aff = s.positions()
    rf = relax(s, resolve_minimizer("fire"))
    ref = s.packing()
    s.set_positions(x_aff)
    r = relax(s, resolve_minimizer("plbfgs", plbfgs_fire_first=10 * rf.iterations))
    assert r.stop_reason != "plbfgs" and r.iterations < 10 * rf.iterations   # FIRE's run, uninterrupted
    dx, same = _same_minimum(ref, s.packing())
    assert dx < 1e-8 and same and "FIRE's first" not in r.message
    s.set_positions(x_aff)
    r = relax(s, resolve_minimizer("plbfgs", plbfgs_fire_first=max(rf.iterations // 10, 1)))
    assert r.converged and r.stop_reason == "plbfgs" and "FIRE's first" in r.message
    dx, same = _same_minimum(ref, s.packing())
    assert dx < 1e-8 and same
    s.close()


def test_quench_cycle_and_decompression_through_the_switch():
    """minimizer="plbfgs" everywhere the switch goes: the quench reaches jamming and P0, a
    cyclic path gives FIRE's curve on an elastic stretch, and decompression finds the same
    jamming point within its resolution. NOTE: not the same phi_j as FIRE's quench: from a random
    start the minimiser's dynamics choose the jammed state; measured here (N = 32 2D, N = 64 3D,
    3 seeds each) per-sample phi_j differs by up to 0.024, in both directions."""
    from granshear import shear
    from granshear.quench import quench

    p = random_packing(32, 2, 0.80, seed=0)
    kw = dict(dphi0=1e-3, dphi_min=1e-5, p_rtol=None)
    a = quench(p, 1e-2, **kw)
    b = quench(p, 1e-2, minimizer="plbfgs", **kw)
    assert b.converged and "plbfgs_memory" in b.params["fire"]
    assert set(b.log["status"]) <= {"converged", "halted_low_energy"}
    # a jammed state at phi_j: at least isostatic, z' >= 2d - 2(d - 1)/N' (N' >= 20 non-rattlers here)
    assert 0.80 <= b.phi_j <= 0.86 and b.pressure >= 1e-2 and b.z_nonrattler_jammed >= 4.0 - 2.0 / 20
    q = a.packing
    ca = shear.cycle(q, 2e-4, 1e-4, cycles=1)
    cb = shear.cycle(q, 2e-4, 1e-4, cycles=1, minimizer="plbfgs")
    assert np.allclose(cb.stress, ca.stress, rtol=0, atol=1e-8 * float(np.max(ca.pressure)))
    da = shear.decompress_to_jamming(q, schedule=lambda P: -1e-3 if P > 1e-3 else -1e-4)
    db = shear.decompress_to_jamming(q, schedule=lambda P: -1e-3 if P > 1e-3 else -1e-4, minimizer="plbfgs")
    assert db.phi_j == pytest.approx(da.phi_j, abs=2e-4)
