"""Contact-model energy, forces and Hessian in the tilted periodic box, and the Newton minimiser
of ``minimizer="newton"`` (`granshear.minimizers.relax_newton`; no LAMMPS here).

Model (paper, Methods): U = sum_<kl> (k_v/2) (1 - r_kl/D_kl)^2 over overlapping pairs,
r_kl = |x_k - x_l - T_kl| with T_kl the lattice translation of the (tilted) cell that makes the
pair a nearest image (Verlet list with a skin); F = -dU/dx; Hessian blocks
K_c = V'' n n^T + (V'/r)(1 - n n^T) (as `granshear.elastic`), H_kk = sum K_c, H_kl = -K_c.
`BondModel`: the same law on a fixed list of bonds, in tension too (the predictor's model).

`newton_minimize`: Newton with a Wolfe line search on the true energy (U is C^1, so phi'(t) is
continuous across contact changes), contacts recomputed every iteration, one non-rattler anchor
pinned (the d translation zero modes eliminated exactly, not tethered), Gauss-Newton terms for
the contacts of rattlers, positive definiteness gated by the inertia of a symmetric LDL^T
(SuperLU in symmetric mode without off-diagonal pivots: the signs of diag(U) are those of D,
Sylvester's law), shifts lam 1 only when that fails, CG preconditioned with the last
factorisation between factorisations. NOTE: a trust-region (Levenberg-Marquardt) version was
tried first and dropped: near jamming its ratio test rejects almost every step as contacts
close inside the region, and the radius collapses (measured N = 256, P0 = 1e-2).
"""
from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.spatial import cKDTree

from .contacts import Contacts, rattlers
from .packing import to_cartesian, to_fractional

__all__ = ["ContactModel", "BondModel", "network", "NewtonOutcome", "newton_minimize", "factor_pd"]


@nb.njit(cache=True)
def _pair_energy_forces(x, i, j, T, dij, k_v):
    """U and F (N, d) of the harmonic contact law over the listed pairs (those with r < D_kl
    count): the hot loop of `ContactModel.energy_forces`."""
    n, d = x.shape
    F = np.zeros((n, d))
    U = 0.0
    for c in range(i.size):
        a, b = i[c], j[c]
        r2 = 0.0
        for q in range(d):
            rq = x[a, q] - x[b, q] - T[c, q]
            r2 += rq * rq
        D = dij[c]
        if r2 < D * D:
            r = np.sqrt(r2)
            h = 1.0 - r / D
            U += 0.5 * k_v * h * h
            f = k_v / D * h / r
            for q in range(d):
                rq = x[a, q] - x[b, q] - T[c, q]
                F[a, q] += f * rq
                F[b, q] -= f * rq
    return U, F


class ContactModel:
    """Energy / forces / Hessian of the harmonic contact law for fixed diameters and cell.

    ``cell``: (d, d) rows = cell vectors (`Packing.cell`). A Verlet list with ``skin`` is built
    from the positions and rebuilt once any particle moved more than skin/2 since."""

    def __init__(self, diameters, cell, k_v: float = 1e3, skin: float = 0.1):
        self.dia = np.asarray(diameters, float)
        self.cell = np.asarray(cell, float)
        self.d = self.cell.shape[0]
        self.n = self.dia.size
        self.k_v = float(k_v)
        self.skin = float(skin)
        self.evaluations = 0
        self._xref = None

    def _build(self, x):
        d, cell = self.d, self.cell
        w = x - to_cartesian(np.floor(to_fractional(x, cell)), cell)  # (wrapped, as Packing.wrapped)
        rc = float(self.dia.max()) + self.skin
        thick = 1.0 / np.linalg.norm(np.linalg.inv(cell), axis=0)
        if np.any(2 * rc >= thick):
            raise ValueError(f"box too small for the Newton contact model: 2 x cutoff {2 * rc:.3g} >= cell "
                             f"thickness {thick.min():.3g}")
        shifts = np.array(np.meshgrid(*([[-1, 0, 1]] * d), indexing="ij")).reshape(d, -1).T
        imgs = np.concatenate([w + to_cartesian(sh.astype(float), cell) for sh in shifts])
        idx = np.tile(np.arange(self.n), len(shifts))
        sm = cKDTree(w).sparse_distance_matrix(cKDTree(imgs), rc, output_type="coo_matrix")
        i, jimg = sm.row, sm.col
        j = idx[jimg]
        k = i < j
        i, jimg, j = i[k], jimg[k], j[k]
        vec = w[i] - imgs[jimg]
        dij = 0.5 * (self.dia[i] + self.dia[j])
        k = np.linalg.norm(vec, axis=1) < dij + self.skin
        self.i, self.j, self.dij = i[k], j[k], dij[k]
        self.T = x[self.i] - x[self.j] - vec[k]          # lattice translations, fixed from now on
        self._xref = x.copy()

    def evaluate(self, x):
        """(U, F (N, d), contacts) at positions ``x``; contacts = overlapping pairs only."""
        x = np.asarray(x, float)
        if self._xref is None or np.max(np.abs(x - self._xref)) > 0.5 * self.skin:
            self._build(x)
        self.evaluations += 1
        r = x[self.i] - x[self.j] - self.T
        dist = np.sqrt(np.einsum("ca,ca->c", r, r))
        on = dist < self.dij
        r, dist, dij, i, j = r[on], dist[on], self.dij[on], self.i[on], self.j[on]
        h = 1.0 - dist / dij
        U = 0.5 * self.k_v * float(np.sum(h * h))
        f = ((self.k_v / dij) * h / dist)[:, None] * r   # force on i from j (repulsive)
        F = np.zeros((self.n, self.d))
        for a in range(self.d):
            F[:, a] = np.bincount(i, f[:, a], self.n) - np.bincount(j, f[:, a], self.n)
        return U, F, Contacts(pairs=np.stack([i, j], 1), vectors=r, distances=dist, dij=dij, n=self.n)

    def energy_forces(self, x):
        """(U, F (N, d)) at positions ``x``, without the contact list (numba; the same law and
        Verlet list as `evaluate`, which it matches to rounding)."""
        x = np.ascontiguousarray(x, dtype=float)
        if self._xref is None or np.max(np.abs(x - self._xref)) > 0.5 * self.skin:
            self._build(x)
        self.evaluations += 1
        return _pair_energy_forces(x, self.i, self.j, np.ascontiguousarray(self.T), self.dij, self.k_v)

    def hessian(self, c: Contacts, gauss_newton: bool = False) -> sp.csr_matrix:
        """Full (N d) x (N d) Hessian of the overlapping contacts ``c`` (CSR); ``gauss_newton``:
        without the tangential V'/r terms (positive semi-definite: sum (k_v/D^2) n n^T)."""
        d, n = self.d, self.n
        r, D = c.distances, c.dij
        V1 = np.zeros_like(r) if gauss_newton else -(self.k_v / D) * (1.0 - r / D)
        V2 = self.k_v / D**2
        nv = c.vectors / r[:, None]
        nn = np.einsum("ca,cb->cab", nv, nv)
        K = (V2[:, None, None] * nn + (V1 / r)[:, None, None] * (np.eye(d)[None] - nn)).reshape(len(r), d * d)
        a, b = (m.ravel() for m in np.meshgrid(np.arange(d), np.arange(d), indexing="ij"))
        i, j = c.pairs[:, 0], c.pairs[:, 1]
        rows, cols, vals = [], [], []
        for p, q, s in ((i, i, 1.0), (j, j, 1.0), (i, j, -1.0), (j, i, -1.0)):
            rows.append((p[:, None] * d + a[None]).ravel())
            cols.append((q[:, None] * d + b[None]).ravel())
            vals.append((s * K).ravel())
        return sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(n * d, n * d)).tocsr()


class BondModel(ContactModel):
    """The contact law on a FIXED list of bonds (pairs), in tension too (no cut at r = D): the
    smooth model whose minimum is the linear-response prediction of the network of the last
    minimum (the predictor of an AQS or volume step). Bond vectors are minimum images in the
    current cell (bonds are shorter than half the cell)."""

    def __init__(self, diameters, cell, pairs, k_v: float = 1e3):
        super().__init__(diameters, cell, k_v=k_v)
        self.i, self.j = np.asarray(pairs[:, 0], int), np.asarray(pairs[:, 1], int)
        self.dij = 0.5 * (self.dia[self.i] + self.dia[self.j])

    def evaluate(self, x):
        x = np.asarray(x, float)
        self.evaluations += 1
        r = x[self.i] - x[self.j]
        r = r - to_cartesian(np.round(to_fractional(r, self.cell)), self.cell)
        dist = np.sqrt(np.einsum("ca,ca->c", r, r))
        h = 1.0 - dist / self.dij
        U = 0.5 * self.k_v * float(np.sum(h * h))
        f = ((self.k_v / self.dij) * h / dist)[:, None] * r
        F = np.zeros((self.n, self.d))
        for a in range(self.d):
            F[:, a] = np.bincount(self.i, f[:, a], self.n) - np.bincount(self.j, f[:, a], self.n)
        return U, F, Contacts(pairs=np.stack([self.i, self.j], 1), vectors=r, distances=dist, dij=self.dij,
                              n=self.n)


def network(c: Contacts, d: int) -> np.ndarray:
    """The non-rattler contacts (pairs) of ``c``: the bonds of the next step's `BondModel`."""
    rat = rattlers(c, d)
    keep = ~rat[c.pairs[:, 0]] & ~rat[c.pairs[:, 1]] if len(c.pairs) else np.zeros(0, bool)
    return c.pairs[keep].copy()


def factor_pd(A: sp.spmatrix):
    """Symmetric LDL^T of ``A`` (SuperLU, symmetric mode, diagonal pivots only) if A is positive
    definite, else None (singular, indefinite, or SuperLU had to pivot off the diagonal)."""
    try:
        lu = spla.splu(sp.csc_matrix(A), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                       options=dict(SymmetricMode=True))
    except RuntimeError:
        return None
    if not np.array_equal(lu.perm_r, lu.perm_c):
        return None
    dU = lu.U.diagonal()
    if not np.all(np.isfinite(dU)) or np.any(dU <= 0):
        return None
    return lu


@dataclass
class NewtonOutcome:
    """Result of `newton_minimize`: final positions, whether the model's mean force met ``ftol``,
    iterations, energy/force evaluations, factorisations, why it stopped, final mean force
    (model, all particles) and the largest lam used."""

    x: np.ndarray
    converged: bool
    iterations: int
    evaluations: int
    factorizations: int
    reason: str
    mean_force: float
    lam_max: float
    precond: object = None   # (anchor, factorisation) of the last Hessian: the next call's preconditioner


def _mean_force(F):
    return float(np.mean(np.sqrt(np.einsum("ia,ia->i", F, F))))


def _line_search(model, x, p, U0, F0, max_move, max_evals=16, c1=1e-4, c2=0.1, t_max=np.inf):
    """Step t along p (N, d) with the strong Wolfe conditions on phi(t) = U(x + t p) (U is C^1:
    phi' = -F.p is continuous across contact changes): expand from t = 1 while phi' < 0,
    (up to ``t_max``), then safeguarded secant on phi'. Returns (t, U, F, contacts) of the best point or None."""
    dphi0 = -float(np.sum(F0 * p))
    if not dphi0 < 0:
        return None
    pmax = float(np.max(np.linalg.norm(p, axis=1)))
    t_cap = min(t_max, max_move / pmax) if pmax > 0 else 1.0
    t, lo, hi, best = min(1.0, t_cap), (0.0, dphi0), None, None
    eps_u = 1e-14 * max(abs(U0), 1e-300)
    for _ in range(max_evals):
        U, F, c = model.evaluate(x + t * p)
        dphi = -float(np.sum(F * p))
        if U > U0 + c1 * t * dphi0 + eps_u or dphi > 0:
            hi = (t, dphi)
        else:
            lo, best = (t, dphi), (t, U, F, c)
            if abs(dphi) <= c2 * abs(dphi0):
                return best
        if hi is None:
            if t >= t_cap:
                return best
            t = min(2.0 * t, t_cap)
        else:
            t = secant_step(lo, hi)
    return best


def secant_step(lo, hi) -> float:
    """The next trial step of a bracketing line search on phi'(t): the secant root of the points
    ``lo`` = (a, phi'(a) < 0) and ``hi`` = (b, phi'(b)), kept 10 % of the bracket away from its
    ends (bisection if phi' does not rise across it)."""
    (a, da), (b, db) = lo, hi
    ts = a - da * (b - a) / (db - da) if db > da else 0.5 * (a + b)
    return float(np.clip(ts, a + 0.1 * (b - a), b - 0.1 * (b - a)))


def _shifted_factor(H, k_v, lam0, lam_safe=None):
    """(LDL^T of H + lam 1, lam, factorisations) with lam = 0 if H is positive definite, else the
    first of lam_safe * 1e-3, lam_safe that is (``lam_safe``: a bound on the negative part of H,
    e.g. `_negative_bound`; default the ladder lam0 k_v, 10 lam0 k_v, ..., k_v); (None, lam, nf)
    if none is."""
    I = sp.identity(H.shape[0], format="csc")
    ladder = [0.0]
    if lam_safe is not None and lam_safe > 0:
        ladder += [1e-3 * lam_safe, 2.0 * lam_safe]
    else:
        lam = lam0 * k_v
        while lam <= k_v:
            ladder.append(lam)
            lam *= 10.0
    nf = 0
    for lam in ladder:
        lu = factor_pd(H + lam * I) if lam > 0 else factor_pd(H)
        nf += 1
        if lu is not None:
            return lu, lam, nf
    return None, ladder[-1], nf


def _negative_bound(model: ContactModel, c: Contacts, gn: np.ndarray) -> float:
    """An upper bound of |lowest eigenvalue| of the negative part of the Hessian: the tangential
    terms (V'/r)(1 - n n^T), V' < 0, of the exact (not Gauss-Newton) contacts, Gershgorin over
    particles (each contact enters two diagonal and two off-diagonal blocks)."""
    w = np.where(gn, 0.0, (model.k_v / c.dij) * (1.0 - c.distances / c.dij) / c.distances)
    per = np.bincount(c.pairs[:, 0], w, c.n) + np.bincount(c.pairs[:, 1], w, c.n) if len(w) else np.zeros(1)
    return float(2.0 * per.max())


def _reduced_hessian(model: ContactModel, c: Contacts, gn: np.ndarray, pos: np.ndarray, m: int, diag=None):
    """(m d x m d) CSC Hessian on the free degrees of freedom (pos: particle -> reduced particle
    index, -1 = pinned): exact blocks, Gauss-Newton blocks (V'/r term dropped) where ``gn``,
    plus ``diag`` (m d,) on the diagonal."""
    d = model.d
    r, D = c.distances, c.dij
    V1 = np.where(gn, 0.0, -(model.k_v / D) * (1.0 - r / D))
    nv = c.vectors / r[:, None]
    nn = np.einsum("ca,cb->cab", nv, nv)
    K = ((model.k_v / D**2)[:, None, None] * nn + (V1 / r)[:, None, None] * (np.eye(d)[None] - nn)).reshape(-1, d * d)
    a, b = (q.ravel() for q in np.meshgrid(np.arange(d), np.arange(d), indexing="ij"))
    pi, pj = pos[c.pairs[:, 0]], pos[c.pairs[:, 1]]
    rows, cols, vals = [], [], []
    for p, q, sgn in ((pi, pi, 1.0), (pj, pj, 1.0), (pi, pj, -1.0), (pj, pi, -1.0)):
        k = (p >= 0) & (q >= 0)
        rows.append((p[k, None] * d + a[None]).ravel())
        cols.append((q[k, None] * d + b[None]).ravel())
        vals.append((sgn * K[k]).ravel())
    if diag is not None:
        rows.append(np.arange(m * d))
        cols.append(np.arange(m * d))
        vals.append(np.asarray(diag, float))
    return sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(m * d, m * d))


def _pcg(H, b, prec, rtol: float, maxit: int):
    """Preconditioned CG for H x = b from 0: (x, status, iterations), status "ok", "maxit" or
    "negative curvature" (x is then the last iterate before it: still a descent direction)."""
    x = np.zeros_like(b)
    r = b.copy()
    z = prec(r)
    p = z.copy()
    rz = r @ z
    bn = np.linalg.norm(b)
    for k in range(maxit):
        Hp = H @ p
        pHp = p @ Hp
        if not pHp > 0:
            return x, "negative curvature", k
        al = rz / pHp
        x += al * p
        r -= al * Hp
        if np.linalg.norm(r) <= rtol * bn:
            return x, "ok", k + 1
        z = prec(r)
        rz_new = r @ z
        p = z + (rz_new / rz) * p
        rz = rz_new
    return x, "maxit", maxit


def newton_minimize(model: ContactModel, x0, ftol: float, max_iter: int = 60, max_move: float = 0.05,
                    lam0: float = 1e-8, cg_rtol: float = 1e-8, cg_maxit: int = 15,
                    unjammed_gn: bool = True, max_factorizations: int = 10, precond=None) -> NewtonOutcome:
    """Newton from ``x0`` until the mean residual force per particle (model, all particles)
    < ``ftol``, on all particles but one pinned non-rattler anchor (the d translations
    eliminated, not tethered): the direction solves H p = F with H = the exact Hessian of the
    contacts between non-rattlers + the Gauss-Newton terms (k_v/D^2) n n^T of contacts that
    involve a rattler (< d + 1 contacts, iteratively) + lam0 k_v on the rattlers' degrees of
    freedom; by CG preconditioned with the last factorisation (``cg_rtol``, ``cg_maxit``), else
    by a fresh LDL^T of H + lam 1 with the smallest lam in {0, lam0 k_v, 10 lam0 k_v, ...} that is
    positive definite (inertia; CG's negative curvature also forces this). The step length comes
    from a Wolfe line search on the true energy (which crosses contact changes), at most
    ``max_move`` per particle. Never goes uphill; stops with converged=False when no descent
    step is found. Without a rigid cluster (fewer than d + 2 non-rattlers: unjammed) every
    particle is treated as a rattler (Gauss-Newton towards zero energy, nothing pinned) unless
    ``unjammed_gn`` is False (then it stops, converged=False). It also stops after
    ``max_factorizations`` factorisations (each costs ~2000 FIRE iterations at N = 1000 here).
    ``precond``: (anchor, factorisation) from an earlier call (`NewtonOutcome.precond`, e.g. the
    last minimum's), used as CG preconditioner while that anchor stays a non-rattler.
    NOTE (measured, N = 256, P0 = 1e-2): rattlers touching the network under compression are
    tangentially unstable (V'/r < 0, ~1e-3): the exact Hessian of all touching particles needs
    lam ~ 1e-4..1e-3 and stalls; rattler and network steps in turn limit-cycle. Gauss-Newton on
    rattler contacts is PSD, moves them with the network, and a rattler can reach zero energy."""
    x = np.array(x0, float)
    d, n = model.d, model.n
    ev0 = model.evaluations
    U, F, c = model.evaluate(x)
    nfac, lam_max = 0, 0.0
    reason = f"max_iter {max_iter} reached"
    anchor, lu, lam, n_bad = -1, None, 0.0, 0
    if precond is not None:
        anchor, lu = precond
        free = np.setdiff1d(np.arange(n), [anchor])
        pos = -np.ones(n, int)
        pos[free] = np.arange(n - 1)

    def _done(*a):
        o = NewtonOutcome(*a)
        o.precond = (anchor, lu) if anchor >= 0 and lu is not None else None
        return o

    for it in range(max_iter):
        fm = _mean_force(F)
        if fm < ftol:
            return _done(x, True, it, model.evaluations - ev0, nfac, "converged", fm, lam_max)
        rat = rattlers(c, d)
        if (~rat).sum() < d + 2:
            # no rigid cluster (unjammed): everyone is a rattler, Gauss-Newton to zero energy,
            # nothing pinned (GN + lam0 k_v 1 is positive definite)
            if not unjammed_gn:
                return _done(x, False, it, model.evaluations - ev0, nfac, "no rigid cluster (unjammed)", fm,
                                     lam_max)
            rat = np.ones(n, bool)
            if anchor != -2:
                anchor, lu, free, pos = -2, None, np.arange(n), np.arange(n)
        elif anchor < 0 or rat[anchor]:
            cnt = np.where(rat, -1, c.counts())
            anchor, lu = int(np.argmax(cnt)), None
            free = np.setdiff1d(np.arange(n), [anchor])
            pos = -np.ones(n, int)
            pos[free] = np.arange(n - 1)
        gn = rat[c.pairs[:, 0]] | rat[c.pairs[:, 1]]
        H = _reduced_hessian(model, c, gn, pos, free.size, np.repeat(np.where(rat[free], lam0 * model.k_v, 0.0), d))
        b = F[free].ravel()
        ls = None
        # NOTE: inexact Newton (Eisenstat-Walker-like): loose CG while far (contacts still
        # changing, steps limited by the line search), tight near the end; a fresh factorisation
        # only when CG meets negative curvature at once, fails twice, or the line search fails.
        rtol = cg_rtol if fm < 1e3 * ftol else 1e-3
        for fresh in ((False, True) if lu is not None else (True,)):
            if fresh:
                if nfac >= max_factorizations:
                    return _done(x, False, it, model.evaluations - ev0, nfac,
                                         f"factorisation budget {max_factorizations} used up", fm, lam_max)
                lu, lam, nf = _shifted_factor(H, model.k_v, lam0, _negative_bound(model, c, gn))
                nfac += nf
                n_bad = 0
                if lu is None:
                    return _done(x, False, it + 1, model.evaluations - ev0, nfac,
                                         "no positive-definite shift up to k_v", fm, lam_max)
                lam_max = max(lam_max, lam)
                sol = lu.solve(b)
            else:
                sol, status, _ = _pcg(H, b, lu.solve, rtol, cg_maxit)
                n_bad = n_bad + 1 if status != "ok" else 0
                if not np.any(sol) or n_bad >= 2:
                    continue
            p = np.zeros_like(x)
            p[free] = sol.reshape(-1, d)
            ls = _line_search(model, x, p, U, F, max_move)
            if ls is not None:
                break
        if ls is None:
            return _done(x, False, it + 1, model.evaluations - ev0, nfac,
                                 f"no descent step along the Newton direction (lam {lam:.1e})", fm, lam_max)
        t, U, F, c = ls
        x = x + t * p
    fm = _mean_force(F)
    return _done(x, fm < ftol, max_iter, model.evaluations - ev0, nfac,
                         "converged" if fm < ftol else reason, fm, lam_max)
