"""Preconditioned L-BFGS on the contact model: the minimiser of ``minimizer="plbfgs"``
(`granshear.minimizers.relax_plbfgs`; no LAMMPS here).

Why: near jamming the Hessian of a packing is ill-conditioned (issue 14: lowest non-zero
eigenvalue ~1e-2..1e-5, largest ~7.6e3 at N = 1000, P0 = 1e-2), so FIRE needs ~sqrt(kappa)
log(1/tol) ~ 1e4 iterations per AQS step. The stiff part of that spectrum is the contact
network's Gauss-Newton stiffness, which is known before the minimisation starts:

    P = sum over pairs with r_kl < D_kl (1 + grow)  of  (k_v / D_kl^2) n n^T   +   mu k_v 1

(n = unit vector of the pair, blocks assembled as the Hessian, `granshear.newton.ContactModel`),
i.e. the Gauss-Newton Hessian of the pairs that touch *or nearly touch* (gap < grow D) at the
start, plus a shift that makes it positive definite (translations, rattlers, opened contacts).
P is factorised (`SOLVERS`: CHOLMOD by default, SuperLU), rebuilt at the current state every
``refresh`` iterations, and used as the initial inverse Hessian H0 = P^{-1} of L-BFGS (Nocedal &
Wright, Alg. 7.4, memory ``memory``); a factorisation may be handed on to the next call
(``precond``). Including the nearly touching pairs is what makes it work: an AQS step of 1e-4 opens and closes contacts whose gaps
are ~1e-4 D, and a preconditioner of the touching pairs only (grow = 0) stalls (measured,
N = 256, P0 = 1e-2: no convergence in 5000 iterations), while grow = 1e-3 converges in ~300-1000
evaluations against FIRE's ~5000-25000 from the same start, at the same minimum
(benchmarks/bench_minimisers.py, docs/minimisers.md).

Line search: U is only accurate to ~1e-11 relative near jamming (h = 1 - r/D ~ 1e-5 is a
difference of numbers ~1), so an energy (Armijo) test cannot resolve the last digits: below
mean forces ~1e-9 it rejects every step. The line search therefore tests sufficient decrease on
U only while the predicted decrease is resolvable (> 1e-10 |U|), and the curvature condition
|phi'(t)| <= c2 |phi'(0)| on the directional derivative phi'(t) = -F(x + t p).p (continuous:
U is C^1) always. NOTE: ASE's PreconLBFGS (ase.optimize.precon) was not used for this reason
too: its Armijo line search works on the energy only.

Never goes uphill while U resolves it; a step that finds no descent resets the memory and
retries along the preconditioned gradient, then stops (converged=False, the reason named).
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .contacts import Contacts
from .newton import ContactModel, NewtonOutcome, _mean_force, secant_step

__all__ = ["preconditioner", "gradient_line_search", "plbfgs_minimize", "SOLVERS", "factorize"]

#: sparse factorisations of P (name -> what it is); "cholmod" is the default
SOLVERS = {
    "cholmod": "supernodal sparse Cholesky (CHOLMOD, through the cholespy package)",
    "superlu": "scipy's SuperLU in symmetric mode (MMD ordering on A^T + A, diagonal pivots)",
}


class _Factor:
    """A factorisation of P with ``shape`` and ``solve(b)`` (b: a vector of P's size)."""

    def __init__(self, P: sp.csc_matrix, solver: str):
        self.shape, self.solver = P.shape, solver
        if solver == "superlu":
            # P is symmetric positive definite: SuperLU's symmetric mode (diagonal pivots) halves
            # the fill of the general LU (measured N = 1000, 3D: 0.79e6 against 1.37e6 nonzeros)
            lu = spla.splu(P, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options=dict(SymmetricMode=True))
            self.solve = lu.solve
        elif solver == "cholmod":
            from cholespy import CholeskySolverD, MatrixType

            P = P.tocsc()
            ch = CholeskySolverD(P.shape[0], P.indptr.astype(np.int32), P.indices.astype(np.int32),
                                 np.ascontiguousarray(P.data, dtype=np.float64), MatrixType.CSC)

            def solve(b):
                out = np.empty(b.shape[0])
                ch.solve(np.ascontiguousarray(b, dtype=np.float64), out)
                return out

            self.solve = solve
        else:
            raise ValueError(f"solver must be one of {sorted(SOLVERS)}, got {solver!r}")


def factorize(P: sp.csc_matrix, solver: str = "cholmod") -> _Factor:
    """A factorisation of the symmetric positive-definite ``P`` by ``solver`` (one of `SOLVERS`).
    NOTE: CHOLMOD's solve is 2.2-3x faster than SuperLU's at N = 1000 in 3D (1.0-1.1 ms against
    2.4-3.2 ms, the same factorisation time; N = 256: 0.12 against 0.45 ms; benchmarks/
    bench_plbfgs_solvers.py), and the solve is the largest part of an L-BFGS iteration."""
    return _Factor(P, solver)


def preconditioner(model: ContactModel, x, mu: float, grow: float) -> sp.csc_matrix:
    """P of the module docstring at positions ``x``: Gauss-Newton stiffness of the pairs with
    r < D (1 + grow), plus mu k_v on the diagonal (positive definite for mu > 0)."""
    if not (math.isfinite(mu) and mu > 0):
        raise ValueError(f"mu must be a finite number > 0 (diagonal shift, x k_v), got {mu!r}")
    if not (math.isfinite(grow) and 0 <= grow < model.skin):
        raise ValueError(f"grow must be a finite number in [0, skin = {model.skin:g}), got {grow!r}")
    x = np.asarray(x, float)
    model.energy_forces(x)       # (re)builds the Verlet list if needed
    model.evaluations -= 1       # not a force evaluation of the minimiser
    r = x[model.i] - x[model.j] - model.T
    dist = np.sqrt(np.einsum("ca,ca->c", r, r))
    on = dist < model.dij * (1.0 + grow)
    c = Contacts(pairs=np.stack([model.i[on], model.j[on]], 1), vectors=r[on], distances=dist[on],
                 dij=model.dij[on], n=model.n)
    H = model.hessian(c, gauss_newton=True)
    return (H + mu * model.k_v * sp.identity(H.shape[0], format="csr")).tocsc()


def gradient_line_search(model: ContactModel, x, p, U0: float, F0, max_move: float, c1: float = 1e-4,
                         c2: float = 0.9, max_evals: int = 20, resolvable: float = 1e-10):
    """Step t along ``p`` (N, d): (t, U, F) of the first trial point that meets
    sufficient decrease (only where c1 t |phi'(0)| > resolvable |U0|) and |phi'(t)| <= c2 |phi'(0)|,
    else the best point with phi'(t) <= 0 found in ``max_evals`` evaluations, else None (also if
    p is not a descent direction). Trial steps: t = 1 (capped so that no particle moves more than
    ``max_move``), doubled while phi' < 0 and the curvature condition fails, safeguarded secant on
    phi' once bracketed."""
    d0 = -float(np.sum(F0 * p))
    if not d0 < 0:
        return None
    pmax = float(np.max(np.linalg.norm(p, axis=1)))
    t_cap = max_move / pmax if pmax > 0 else 1.0
    t = min(1.0, t_cap)
    lo, hi, best = (0.0, d0), None, None
    floor = resolvable * abs(U0)
    for _ in range(max_evals):
        U, F = model.energy_forces(x + t * p)
        if not math.isfinite(U):
            hi = (t, abs(d0))
        else:
            d = -float(np.sum(F * p))
            uphill = abs(c1 * t * d0) > floor and U > U0 + c1 * t * d0
            if uphill or d > c2 * abs(d0):
                hi = (t, d)
            else:
                lo, best = (t, d), (t, U, F)
                if d >= -c2 * abs(d0) or t >= t_cap:
                    return best
        if hi is None:
            t = min(2.0 * t, t_cap)
        else:
            t = secant_step(lo, hi)
    return best


@nb.njit(cache=True)
def _two_loop_first(S, Y, R, newest, count, q):
    """First loop of the L-BFGS recursion (newest pair first) over the ring buffers S, Y (m, n),
    R = 1/(s.y) (m,): updates q in place, returns the alphas (by age, newest first)."""
    m = S.shape[0]
    al = np.zeros(count)
    for k in range(count):
        c = (newest - k) % m
        a = R[c] * np.dot(S[c], q)
        al[k] = a
        q -= a * Y[c]
    return al


@nb.njit(cache=True)
def _two_loop_second(S, Y, R, newest, count, z, al):
    """Second loop (oldest pair first): z <- z + (alpha - rho y.z) s, in place."""
    m = S.shape[0]
    for k in range(count - 1, -1, -1):
        c = (newest - k) % m
        z += (al[k] - R[c] * np.dot(Y[c], z)) * S[c]


def plbfgs_minimize(model: ContactModel, x0, ftol: float, memory: int = 50, mu: float = 1e-3,
                    grow: float = 1e-3, max_iter: int = 10_000, max_move: float = 0.05,
                    halt_energy: float = -1.0, refresh: int = 0, precond=None,
                    solver: str = "cholmod", trace: list = None) -> NewtonOutcome:
    """L-BFGS with H0 = P^{-1} (`preconditioner` at ``x0``) from ``x0`` until the mean residual
    force per particle of the model < ``ftol`` (or U/N < ``halt_energy`` if that is > 0: reason
    "halted_low_energy", converged=True). ``memory``: number of (s, y) pairs kept. Stops with
    converged=False after ``max_iter`` iterations or when no descent step is found even along
    the preconditioned gradient. ``refresh`` > 0: P is rebuilt at the current state every
    ``refresh`` iterations (the network of a long minimisation is no longer the start's), and
    once more before giving up on a failed line search. ``precond``: (factorisation, age in
    iterations) of an earlier call's P (`NewtonOutcome.precond`: e.g. the last AQS step's), used
    instead of a fresh one while its age stays below ``refresh`` (any positive-definite P gives the
    same minimum; only the speed changes). ``solver``: the factorisation of P (`SOLVERS`).
    ``trace``: a list that gets the mean residual force of every iterate (benchmarks). Returns a
    `NewtonOutcome` (factorizations = fresh factorisations of P, lam_max = mu k_v, precond =
    (factorisation, age) for the next call)."""
    if isinstance(memory, bool) or not isinstance(memory, (int, np.integer)) or memory < 1:
        raise ValueError(f"memory must be an integer >= 1 (L-BFGS pairs kept), got {memory!r}")
    if not (math.isfinite(ftol) and ftol > 0):
        raise ValueError(f"ftol must be a finite number > 0 (mean residual force per particle), got {ftol!r}")
    x = np.array(x0, float)
    ev0 = model.evaluations
    if isinstance(refresh, bool) or not isinstance(refresh, (int, np.integer)) or refresh < 0:
        raise ValueError(f"refresh must be an integer >= 0 (iterations between preconditioner rebuilds), "
                         f"got {refresh!r}")
    if solver not in SOLVERS:
        raise ValueError(f"solver must be one of {sorted(SOLVERS)}, got {solver!r}")

    def factor(xx):
        return factorize(preconditioner(model, xx, mu, grow), solver)

    if precond is not None and refresh and precond[1] < refresh and getattr(precond[0], "solver", None) == solver:
        lu, nfac, last_fac = precond[0], 0, -int(precond[1])
    else:
        lu, nfac, last_fac = factor(x), 1, 0
    U, F = model.energy_forces(x)
    m = int(memory)
    S, Y, R = np.zeros((m, x.size)), np.zeros((m, x.size)), np.zeros(m)
    newest, count = -1, 0
    n_pos = model.n

    def done(conv, it, reason):
        o = NewtonOutcome(x, conv, it, model.evaluations - ev0, nfac, reason, _mean_force(F), mu * model.k_v)
        o.precond = (lu, it - last_fac)
        return o

    for it in range(max_iter):
        if not math.isfinite(U):
            return done(False, it, "non-finite energy")
        mf = _mean_force(F)
        if trace is not None:
            trace.append(mf)
        if mf < ftol:
            return done(True, it, "converged")
        if halt_energy > 0 and U / n_pos < halt_energy:
            return done(True, it, "halted_low_energy")
        if refresh and it - last_fac >= refresh:
            lu, nfac, last_fac = factor(x), nfac + 1, it
        g = -F.ravel()
        q = g.copy()
        al = _two_loop_first(S, Y, R, newest, count, q)
        # NOTE: no scaling H0 = gamma P^-1 (gamma = s.y / s.P s, the usual L-BFGS choice): measured
        # (N = 256, P0 = 1e-2, 10 AQS steps) it needs 3-4x MORE evaluations; P's own scale is right
        z = lu.solve(q)
        _two_loop_second(S, Y, R, newest, count, z, al)
        p = -z.reshape(x.shape)
        ls = gradient_line_search(model, x, p, U, F, max_move)   # (p = -P^{-1} g while count == 0)
        if ls is None and count:   # lost descent or no step: restart along -P^{-1} g
            newest, count = -1, 0
            p = -lu.solve(g).reshape(x.shape)
            ls = gradient_line_search(model, x, p, U, F, max_move)
        if ls is None and refresh and last_fac != it:   # and once more with a fresh P
            lu, nfac, last_fac = factor(x), nfac + 1, it
            p = -lu.solve(g).reshape(x.shape)
            ls = gradient_line_search(model, x, p, U, F, max_move)
        if ls is None:
            return done(False, it, "no descent step along the preconditioned gradient")
        t, U1, F1 = ls
        s = (t * p).ravel()
        y = (F - F1).ravel()
        x = x + t * p
        U, F = U1, F1
        sy = float(s @ y)
        if sy > 1e-300:
            newest = (newest + 1) % m
            S[newest], Y[newest], R[newest] = s, y, 1.0 / sy
            count = min(count + 1, m)
    return done(_mean_force(F) < ftol, max_iter,
                "converged" if _mean_force(F) < ftol else f"max_iter {max_iter} reached")
