"""Contact-model energy, forces and Hessian in the tilted periodic box, and a trust-region Newton
minimiser on the non-rattlers (the fast phase of ``minimizer="newton"``, `granshear.minimizers`).

Model (paper, Methods): U = sum_<kl> (k_v/2) (1 - r_kl/D_kl)^2 over overlapping pairs,
r_kl = |x_k - x_l - T_kl| with T_kl the lattice translation of the (tilted) cell that makes the
pair a nearest image; forces F = -dU/dx; Hessian blocks K_c = V'' n n^T + (V'/r)(1 - n n^T)
(same as `granshear.elastic`), H_kk = sum K_c, H_kl = -K_c.

Trust-region Newton (Levenberg-Marquardt form, More & Sorensen 1983 / Nocedal & Wright Alg. 4.1):
the step p solves (H + lam 1) p = -g on the free degrees of freedom = the non-rattlers (< d + 1
contacts, iteratively; recomputed every iteration from the current contacts) minus one pinned
anchor particle (exact elimination of the d translation zero modes -- not a tether). lam = 0 is
used when H is positive definite and the Newton step fits the trust radius; else lam > 0 is
raised until both hold. Positive definiteness is certified by the inertia of a symmetric LDL^T
factorisation (SuperLU in symmetric mode, no off-diagonal pivoting: the signs of diag(U) are the
signs of D, Sylvester's law). Steps are accepted on the energy (ratio actual / predicted
decrease > eta) and, where the predicted decrease is below double-precision resolution of U, on
the gradient norm. The trust radius starts at the overlap scale. Rattlers do not move here.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.spatial import cKDTree

from .contacts import Contacts, rattlers

__all__ = ["ContactModel", "NewtonOutcome", "newton_minimize", "factor_pd"]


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
        s = np.linalg.solve(cell.T, x.T).T
        w = (s - np.floor(s)) @ cell
        rc = float(self.dia.max()) + self.skin
        thick = 1.0 / np.linalg.norm(np.linalg.inv(cell), axis=0)
        if np.any(2 * rc >= thick):
            raise ValueError(f"box too small for the Newton contact model: 2 x cutoff {2 * rc:.3g} >= cell "
                             f"thickness {thick.min():.3g}")
        shifts = np.array(np.meshgrid(*([[-1, 0, 1]] * d), indexing="ij")).reshape(d, -1).T
        imgs = np.concatenate([w + sh @ cell for sh in shifts])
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

    def evaluate(self, x, hessian_rows=None):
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

    def hessian(self, c: Contacts) -> sp.csr_matrix:
        """Full (N d) x (N d) Hessian of the overlapping contacts ``c`` (CSR)."""
        d, n = self.d, self.n
        r, D = c.distances, c.dij
        V1 = -(self.k_v / D) * (1.0 - r / D)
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
    """Result of `trust_newton`: final positions, whether the model's mean force met ``ftol``,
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


def _mean_force(F):
    return float(np.mean(np.sqrt(np.einsum("ia,ia->i", F, F))))


def _line_search(model, x, p, U0, F0, max_move, max_evals=16, c1=1e-4, c2=0.1):
    """Step t along p (N, d) with the strong Wolfe conditions on phi(t) = U(x + t p) (U is C^1:
    phi' = -F.p is continuous across contact changes): expand from t = 1 while phi' < 0,
    then safeguarded secant on phi'. Returns (t, U, F, contacts) of the best point or None."""
    dphi0 = -float(np.sum(F0 * p))
    if not dphi0 < 0:
        return None
    pmax = float(np.max(np.linalg.norm(p, axis=1)))
    t_cap = max_move / pmax if pmax > 0 else 1.0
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
            (a, da), (b, db) = lo, hi
            ts = a - da * (b - a) / (db - da) if db > da else 0.5 * (a + b)
            t = float(np.clip(ts, a + 0.1 * (b - a), b - 0.1 * (b - a)))
    return best


def _shifted_factor(H, k_v, lam0):
    """(LDL^T of H + lam 1, lam, factorisations) with the smallest lam in {0, lam0 k_v,
    10 lam0 k_v, ...} <= k_v that makes it positive definite; (None, lam, nf) if none does."""
    I = sp.identity(H.shape[0], format="csc")
    lam, nf = 0.0, 0
    while lam <= k_v:
        lu = factor_pd(H + lam * I) if lam > 0 else factor_pd(H)
        nf += 1
        if lu is not None:
            return lu, lam, nf
        lam = lam0 * k_v if lam == 0 else 10.0 * lam
    return None, lam, nf


def newton_minimize(model: ContactModel, x0, ftol: float, max_iter: int = 60, max_move: float = 0.05,
                    lam0: float = 1e-8) -> NewtonOutcome:
    """Newton from ``x0`` until the mean residual force per particle (model, all particles)
    < ``ftol``. Each iteration takes a step on the non-rattlers (one anchor pinned: the d
    translations eliminated) and then one on the rattlers that touch anything (non-rattlers held),
    each from (H + lam 1) p = F with the smallest lam in {0, lam0 k_v, 10 lam0 k_v, ...} that
    makes that block of the Hessian positive definite (LDL^T inertia), each with a Wolfe line
    search on the true energy (which crosses contact changes), at most ``max_move`` per particle.
    Never goes uphill; stops with converged=False when no group can make a descent step."""
    x = np.array(x0, float)
    d, n = model.d, model.n
    ev0 = model.evaluations
    U, F, c = model.evaluate(x)
    nfac, lam_max = 0, 0.0
    reason = f"max_iter {max_iter} reached"
    for it in range(max_iter):
        fm = _mean_force(F)
        if fm < ftol:
            return NewtonOutcome(x, True, it, model.evaluations - ev0, nfac, "converged", fm, lam_max)
        rat = rattlers(c, d)
        nr = np.flatnonzero(~rat)
        if nr.size < d + 2:
            return NewtonOutcome(x, False, it, model.evaluations - ev0, nfac, "no rigid cluster (unjammed)", fm,
                                 lam_max)
        moved = False
        for name in ("non-rattlers", "rattlers"):
            if name == "non-rattlers":
                grp = nr[1:]                                            # pin the anchor nr[0]
            else:
                rat = rattlers(c, d)
                grp = np.flatnonzero(rat & (c.counts() > 0))
            if grp.size == 0 or np.sum(np.linalg.norm(F[grp], axis=1)) < 0.05 * ftol * n:
                continue
            dof = (grp[:, None] * d + np.arange(d)[None]).ravel()
            H = model.hessian(c)[dof][:, dof].tocsc()
            lu, lam, nf = _shifted_factor(H, model.k_v, lam0)
            nfac += nf
            if lu is None:
                reason = f"{name}: no positive-definite shift up to k_v"
                continue
            lam_max = max(lam_max, lam)
            p = np.zeros_like(x)
            p[grp] = lu.solve(F[grp].ravel()).reshape(-1, d)
            ls = _line_search(model, x, p, U, F, max_move)
            if ls is None:
                reason = f"{name}: no descent step along the Newton direction (lam {lam:.1e})"
                continue
            t, U, F, c = ls
            x = x + t * p
            moved = True
        if not moved:
            return NewtonOutcome(x, False, it + 1, model.evaluations - ev0, nfac, reason, _mean_force(F), lam_max)
    fm = _mean_force(F)
    return NewtonOutcome(x, fm < ftol, max_iter, model.evaluations - ev0, nfac,
                         "converged" if fm < ftol else reason, fm, lam_max)
