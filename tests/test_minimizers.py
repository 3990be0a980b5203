"""The minimiser switch and the newton hybrid (granshear.minimizers, granshear.newton): the contact
model against LAMMPS, the PD gate, the same minimum as the paper's FIRE (2D, 3D, rattlers, AQS
steps through plastic events), unjammed packings and forced failures falling back to FIRE."""
from dataclasses import asdict

import numpy as np
import pytest
import scipy.sparse as sp

from granshear import newton as nw
from granshear.contacts import find_contacts, rattlers
from granshear.lammps_runtime import FireParams, LammpsSession
from granshear.minimizers import MINIMIZERS, NewtonParams, relax, relax_newton, resolve_minimizer
from granshear.packing import random_packing


def _cell(s):
    return s.packing().cell


def _strain(s, de):
    L, t = s.box()
    s.command(f"change_box all xy final {float(t[0] + de * L[1])!r} remap units box")
    s.command("run 0 post no")


def _jammed(n, d, phi, seed=0):
    s = LammpsSession(random_packing(n, d, phi, seed=seed))
    s.minimize(FireParams())
    return s


def _same_minimum(pa, pb, tol_x=1e-8):
    """Non-rattler positions (mean translation removed) and non-rattler contact network."""
    ca, cb = find_contacts(pa), find_contacts(pb)
    ra, rb = rattlers(ca, pa.d), rattlers(cb, pb.d)
    nr = ~ra & ~rb
    dx = pa.minimum_image(pb.positions - pa.positions)
    dx -= dx[nr].mean(0)
    net = lambda c, r: {tuple(q) for q in c.pairs[~r[c.pairs[:, 0]] & ~r[c.pairs[:, 1]]]}  # noqa: E731
    return float(np.abs(dx[nr]).max()), net(ca, ra) == net(cb, rb)


def _assert_same_minimum_as_fire(s, pf, other, step):
    """Minimise the session's (affinely strained) state with FIRE and, from the same start, with
    ``other``: LAMMPS certifies the other's state, and it is FIRE's minimum (non-rattler positions
    to 1e-8, the network, sigma on the scale of P to 1e-9, P to 1e-9). Returns (FIRE's result,
    the other's result, FIRE's packing); the session is left at the other's minimum."""
    x_aff = s.positions()
    rf = relax(s, pf)
    a, oa = s.packing(), s.observables()
    s.set_positions(x_aff)
    ro = relax(s, other)
    b, ob = s.packing(), s.observables()
    assert ro.converged and ob["mean_force"] < 1e-11   # LAMMPS' own certificate
    dx, same_net = _same_minimum(a, b)
    assert dx < 1e-8 and same_net, (step, dx, ro.message)
    assert ob["shear_stress"] == pytest.approx(oa["shear_stress"], abs=1e-9 * oa["pressure"])
    assert ob["pressure"] == pytest.approx(oa["pressure"], rel=1e-9)
    return rf, ro, a


# ---------------------------------------------------------------------- the switch
def test_default_is_the_papers_fire_and_old_stored_params_resolve_exactly():
    assert resolve_minimizer(None) == FireParams() and type(resolve_minimizer(None)) is FireParams
    old = asdict(FireParams(tol=1e-10, tmax=3.0))            # what a run stored before "newton"
    p = resolve_minimizer(old)
    assert type(p) is FireParams and p == FireParams(tol=1e-10, tmax=3.0)
    nwp = resolve_minimizer("newton", newton_switch=1e-7)
    assert isinstance(nwp, NewtonParams) and isinstance(nwp, FireParams) and nwp.newton_switch == 1e-7
    assert resolve_minimizer(asdict(nwp)) == nwp               # stored newton params resume too
    assert "newton" in MINIMIZERS and "fire" in MINIMIZERS


@pytest.mark.parametrize("bad", [dict(newton_switch=-1.0), dict(newton_maxiter=1.5), dict(newton_lam0=float("nan"))])
def test_bad_newton_params_name_the_parameter(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        resolve_minimizer("newton", **bad)
    with pytest.raises(TypeError, match="unknown minimiser parameter"):
        resolve_minimizer("fire", newton_switch=1e-6)


# ---------------------------------------------------------------------- the model
@pytest.mark.parametrize("d,phi", [(2, 0.88), (3, 0.70)])
def test_contact_model_matches_lammps_and_hessian_matches_finite_differences(d, phi):
    s = _jammed(48, d, phi)
    _strain(s, 0.013)                     # tilted box, off equilibrium
    x = s.positions()
    m = nw.ContactModel(s.diameters, _cell(s))
    U, F, c = m.evaluate(x)
    assert np.allclose(F, s.forces(), atol=1e-10)
    assert U / s.n == pytest.approx(s.energy_per_particle(), rel=1e-10)
    H = m.hessian(c).toarray()
    h = 1e-7
    k = 5 * d + 1
    xp, xm = x.copy(), x.copy()
    xp[k // d, k % d] += h
    xm[k // d, k % d] -= h
    col = -(m.evaluate(xp)[1] - m.evaluate(xm)[1]).ravel() / (2 * h)
    assert np.allclose(H[:, k], col, atol=1e-5 * np.abs(H).max())
    s.close()


def test_pd_gate():
    A = sp.csc_matrix(np.array([[2.0, -1.0, 0.0], [-1.0, 2.0, -1.0], [0.0, -1.0, 2.0]]))
    assert nw.factor_pd(A) is not None
    assert nw.factor_pd(A - 3.0 * sp.identity(3)) is None          # indefinite
    assert nw.factor_pd(sp.csc_matrix(np.diag([1.0, 0.0, 1.0]))) is None   # singular


# ---------------------------------------------------------------------- same minimum as FIRE
@pytest.mark.parametrize("d,phi", [(2, 0.86), (3, 0.67)])
def test_newton_and_fire_reach_the_same_minima_over_aqs_steps(d, phi):
    s = _jammed(64, d, phi, seed=1)
    pf, pn = resolve_minimizer("fire"), resolve_minimizer("newton")
    relax(s, pn)                                           # leaves the network for the predictor
    n_newton = 0
    for step in range(4):
        _strain(s, 1e-3)
        rf, rn, _ = _assert_same_minimum_as_fire(s, pf, pn, step)
        n_newton += rn.stop_reason == "newton"
        assert rn.evaluations > 0 and rf.evaluations > 0
    assert n_newton >= 2                                   # the Newton path did the work
    s.close()


def test_packing_with_rattlers_reaches_the_same_minimum_and_rattlers_carry_no_force():
    s = _jammed(80, 3, 0.655, seed=3)
    p0 = s.packing()
    assert rattlers(find_contacts(p0), 3).sum() > 0
    _strain(s, 2e-3)
    x_aff = s.positions()
    relax(s, resolve_minimizer("fire"))
    a = s.packing()
    s.set_positions(x_aff)
    r = relax(s, resolve_minimizer("newton", newton_switch=1e-5))
    b = s.packing()
    dx, same_net = _same_minimum(a, b)
    assert r.converged and s.mean_force() < 1e-11 and dx < 1e-8 and same_net, r.message
    s.close()


def _one_step_before_a_plastic_event(seed=4):
    """A small 2D session sheared with FIRE in steps of 1e-3 until the stress drops, then put
    back to the last state before the drop and given the affine step into it (unminimised)."""
    s = _jammed(40, 2, 0.86, seed=seed)
    pf = resolve_minimizer("fire")
    sig = s.shear_stress()
    before = None
    for _ in range(300):
        x_prev = s.positions()
        L_prev, t_prev = s.box()
        _strain(s, 1e-3)
        relax(s, pf)
        new = s.shear_stress()
        if new < sig - 1e-3 * abs(s.pressure()):
            before = (x_prev, t_prev)
            break
        sig = new
    assert before is not None, "no plastic event found"
    s.command(f"change_box all xy final {float(before[1][0])!r} remap units box")
    s.set_positions(before[0])
    _strain(s, 1e-3)
    return s


def _assert_minimum_not_saddle(s):
    """LAMMPS certifies the state and its non-rattler Hessian is positive semi-definite."""
    assert s.mean_force() < 1e-11
    p = s.packing()
    m = nw.ContactModel(p.diameters, p.cell)
    _, _, c = m.evaluate(p.positions)
    keep = np.flatnonzero(~rattlers(c, p.d))
    dof = (keep[:, None] * p.d + np.arange(p.d)).ravel()
    w = np.linalg.eigvalsh(m.hessian(c).toarray()[np.ix_(dof, dof)])
    assert w.min() > -1e-8 * w.max()


def test_before_a_plastic_event_newton_returns_a_minimum():
    """Shear a small 2D packing with FIRE until the stress drops; from the state before the drop
    the newton hybrid must return a state that LAMMPS certifies and whose non-rattler Hessian
    is positive semi-definite (a minimum, not a saddle)."""
    s = _one_step_before_a_plastic_event()
    r = relax(s, resolve_minimizer("newton", newton_switch=1e-4))
    assert r.converged
    _assert_minimum_not_saddle(s)
    s.close()


# ---------------------------------------------------------------------- failures fall back
def test_unjammed_packing_falls_back_to_fire_and_converges():
    s = LammpsSession(random_packing(40, 3, 0.40, seed=2))
    r = relax(s, resolve_minimizer("newton"))
    assert r.converged and s.mean_force() < 1e-11 and s.energy_per_particle() < 1e-20
    assert "FIRE" in r.message or r.stop_reason != "newton"
    # with the quench's early stop, an unjammed state returns as halted, like FIRE
    s2 = LammpsSession(random_packing(40, 3, 0.40, seed=2))
    r2 = relax(s2, resolve_minimizer("newton"), halt_energy_per_particle=1e-13)
    assert r2.status in ("halted_low_energy", "converged")
    s.close()
    s2.close()


def test_forced_newton_failure_falls_back_to_fire_and_says_so():
    def failing(model, x, **kw):
        return nw.NewtonOutcome(x, False, 3, 3, 1, "forced failure", 1.0, 0.0)

    def raising(model, x, **kw):
        raise np.linalg.LinAlgError("forced")

    for fake, word in ((failing, "forced failure"), (raising, "raised LinAlgError")):
        s = _jammed(48, 3, 0.70, seed=5)
        _strain(s, 1e-3)
        x_aff = s.positions()
        r = relax_newton(s, resolve_minimizer("newton"), _newton=fake)
        assert r.converged and s.mean_force() < 1e-11
        assert word in r.message and "FIRE" in r.message and r.stop_reason != "newton"
        s.set_positions(x_aff)
        relax(s, resolve_minimizer("fire"))
        s.close()


def test_quench_through_the_switch():
    from granshear.quench import quench

    p = random_packing(32, 2, 0.80, seed=0)
    kw = dict(dphi0=1e-3, dphi_min=1e-5, p_rtol=None)   # a short protocol: the switch, not the physics
    a = quench(p, 1e-2, **kw)
    b = quench(p, 1e-2, minimizer="newton", **kw)
    assert b.converged and b.params["fire"]["newton_switch"] == 1e-6
    assert set(b.log["status"]) <= {"converged", "halted_low_energy"}
    # NOTE: not the same phi_j to 1e-5: unjammed states are degenerate (FIRE halts at E/N < e_jam,
    # Newton goes to E = 0 elsewhere) and the quench then compresses different configurations;
    # measured here 0.83779 (FIRE) vs 0.83751 (newton), N = 32, 2D
    assert b.phi_j == pytest.approx(a.phi_j, abs=3e-3)


def test_aqs_through_the_switch_gives_the_fire_curve():
    from granshear.shear import aqs

    s = _jammed(48, 2, 0.86, seed=6)
    p = s.packing()
    s.close()
    a = aqs(p, 5e-3, 1e-3)
    b = aqs(p, 5e-3, 1e-3, minimizer="newton")
    assert b.params["minimizer"]["newton_switch"] == 1e-6
    assert np.allclose(b.stress, a.stress, rtol=0, atol=1e-8 * float(np.max(a.pressure)))
    assert np.allclose(b.pressure, a.pressure, rtol=1e-8)
