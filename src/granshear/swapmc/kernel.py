"""Numba kernels of the hard-sphere / hard-disk swap Monte Carlo.

State layout (shared by every kernel here)
------------------------------------------
``xd`` : (N, 4) float64, rows (x, y, z, D): *unwrapped* positions and the diameter, packed in
    one row so that a neighbour test touches a single cache line. In d = 2, z = 0 always and
    the z box length is 1 (never used).
``box`` : (3,) float64 edge lengths (orthorhombic box only; swap MC never runs tilted).
``rng`` : (4,) uint64, the xoshiro256** state. It is the only source of randomness: storing it
    (4 integers) and ``xd`` is enough to continue the same Markov chain bit for bit.

Neighbour structure
-------------------
Two Verlet lists with image shifts, kept *incrementally* (see the block comment above
`init_lists`): list B with the uniform cutoff ``rc = D_max + skin`` (D_max = largest diameter
present) for swap tests -- swaps move diameters around, and D_max is the largest contact
distance any pair can ever have -- and the tighter list A with pair cutoffs (D_i + D_j)/2 +
skin for displacement tests (a superset: after an accepted swap the particle that grew gains its
new pairs, the one that shrank keeps its entries; a particle's refresh makes its list exact). The
accept/reject decision never depends on the lists (it is exact either way and computed with
bitwise the same numbers as a minimum-image formula), so the Markov chain is the same for every
skin, capacity and refresh history -- a property the tests check.

Moves (one "sweep" = N attempted moves of either kind)
------------------------------------------------------
- displacement (probability 1 - swap_fraction): a random particle, a uniform step in
  [-delta, delta]^d; accepted iff no overlap results.
- swap (probability swap_fraction): two distinct random particles exchange diameters;
  accepted iff no overlap results. Only the particle receiving the larger diameter needs a
  test (the other shrinks; their mutual contact distance is unchanged).
Both proposals are symmetric, so acceptance by the hard-core constraint alone satisfies
detailed balance (Berthier et al., PRL 116, 238002 (2016); paper, Methods "Swap algorithm").
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = ["seed_state", "build_list", "init_lists", "run_moves", "swap_order", "gap_histogram", "count_overlaps",
           "soft_forces", "min_gap_ratio"]

_U64 = np.uint64
_INV53 = 1.0 / 9007199254740992.0


def seed_state(seed: int) -> np.ndarray:
    """xoshiro256** state (4 uint64, never all zero) from a non-negative integer seed."""
    s = np.random.SeedSequence(int(seed)).generate_state(4, dtype=np.uint64)
    if not s.any():
        s[0] = 1
    return s


@nb.njit(inline="always", cache=True)
def _rotl(x, k):
    return (x << _U64(k)) | (x >> _U64(64 - k))


@nb.njit(inline="always", cache=True)
def _next_u64(s):
    s0, s1, s2, s3 = s[0], s[1], s[2], s[3]
    result = _rotl(s1 * _U64(5), 7) * _U64(9)
    t = s1 << _U64(17)
    s2 ^= s0
    s3 ^= s1
    s1 ^= s2
    s0 ^= s3
    s2 ^= t
    s3 = _rotl(s3, 45)
    s[0], s[1], s[2], s[3] = s0, s1, s2, s3
    return result


@nb.njit(inline="always", cache=True)
def _uniform(s):
    """Uniform double in [0, 1) with 53 random bits."""
    return float(_next_u64(s) >> _U64(11)) * _INV53


@nb.njit(inline="always", cache=True)
def _randint(s, n):
    return min(int(_uniform(s) * n), n - 1)


@nb.njit(inline="always", cache=True)
def _xo(s0, s1, s2, s3):
    """xoshiro256** step on local state: returns (uniform double in [0, 1), new state)."""
    result = _rotl(s1 * _U64(5), 7) * _U64(9)
    t = s1 << _U64(17)
    s2 ^= s0
    s3 ^= s1
    s1 ^= s2
    s0 ^= s3
    s2 ^= t
    s3 = _rotl(s3, 45)
    return float(result >> _U64(11)) * _INV53, s0, s1, s2, s3


@nb.njit(inline="always", cache=True)
def _mi(dx, L, invL):
    return dx - L * math.floor(dx * invL + 0.5)


# --------------------------------------------------------------------------- neighbour list
@nb.njit(cache=True)
def build_list(xd, box, d, rc, nbr, nn, ref):
    """Fill the Verlet list (full, both directions) with all pairs closer than ``rc`` and set
    ``ref`` to the current positions. Returns the largest neighbour count found; if it exceeds
    ``nbr.shape[1]`` the list is incomplete and the caller must enlarge ``nbr`` and call again.

    Uses a cell list when every dimension holds >= 3 cells of size >= rc, else all pairs.
    """
    n = xd.shape[0]
    cap = nbr.shape[1]
    rc2 = rc * rc
    Lx, Ly, Lz = box[0], box[1], box[2]
    iLx, iLy, iLz = 1.0 / Lx, 1.0 / Ly, 1.0 / Lz
    for i in range(n):
        nn[i] = 0
        ref[i, 0] = xd[i, 0]
        ref[i, 1] = xd[i, 1]
        ref[i, 2] = xd[i, 2]
    nx = int(Lx / rc)
    ny = int(Ly / rc)
    nz = int(Lz / rc) if d == 3 else 1
    use_cells = nx >= 3 and ny >= 3 and (nz >= 3 or d == 2)
    worst = 0
    if not use_cells:
        for i in range(n):
            for j in range(i + 1, n):
                dx = _mi(xd[i, 0] - xd[j, 0], Lx, iLx)
                dy = _mi(xd[i, 1] - xd[j, 1], Ly, iLy)
                dz = _mi(xd[i, 2] - xd[j, 2], Lz, iLz) if d == 3 else 0.0
                if dx * dx + dy * dy + dz * dz < rc2:
                    if nn[i] < cap:
                        nbr[i, nn[i]] = j
                    if nn[j] < cap:
                        nbr[j, nn[j]] = i
                    nn[i] += 1
                    nn[j] += 1
        for i in range(n):
            worst = max(worst, nn[i])
            nn[i] = min(nn[i], cap)
        return worst
    ncell = nx * ny * nz
    head = np.full(ncell, -1, np.int64)
    nxt = np.empty(n, np.int64)
    cell = np.empty(n, np.int64)
    for i in range(n):
        cx = int(math.floor(xd[i, 0] * iLx * nx)) % nx
        cy = int(math.floor(xd[i, 1] * iLy * ny)) % ny
        cz = (int(math.floor(xd[i, 2] * iLz * nz)) % nz) if d == 3 else 0
        c = (cz * ny + cy) * nx + cx
        cell[i] = c
        nxt[i] = head[c]
        head[c] = i
    zr = 1 if d == 3 else 0
    for i in range(n):
        c = cell[i]
        cx = c % nx
        cy = (c // nx) % ny
        cz = c // (nx * ny)
        cnt = 0
        for oz in range(-zr, zr + 1):
            for oy in range(-1, 2):
                for ox in range(-1, 2):
                    cc = ((((cz + oz) % nz) * ny + (cy + oy) % ny) * nx + (cx + ox) % nx)
                    j = head[cc]
                    while j >= 0:
                        if j != i:
                            dx = _mi(xd[i, 0] - xd[j, 0], Lx, iLx)
                            dy = _mi(xd[i, 1] - xd[j, 1], Ly, iLy)
                            dz = _mi(xd[i, 2] - xd[j, 2], Lz, iLz) if d == 3 else 0.0
                            if dx * dx + dy * dy + dz * dz < rc2:
                                if cnt < cap:
                                    nbr[i, cnt] = j
                                cnt += 1
                        j = nxt[j]
        worst = max(worst, cnt)
        nn[i] = min(cnt, cap)
    return worst


# --------------------------------------------------------------------------- the MC kernel
# Incremental Verlet lists (NOTE: chosen over a global rebuild, which at phi = 0.55 and N = 1000
# was needed every ~1.5 sweeps and cost ~5 sweeps of moves each time). Invariants:
#   (a) every particle is within skin/2 of its reference position ref_i;
#   (b) j is in i's list B  <=>  |ref_i - ref_j| < rc  (min image; symmetric lists);
#   (c) A ⊆ B, symmetric, and j in A_i whenever |ref_i - ref_j| < (D_i + D_j)/2 + skin.
# A pair absent from the lists therefore has r >= rc - skin = D_max, so no proposal or swap can
# make it overlap. When a proposal would take i beyond skin/2 of ref_i, i alone is "refreshed":
# ref_i := x_i, its list is recomputed from the cell list of references and the lists of its old
# and new neighbours are edited. Cells (size >= rc) hold references, not positions; ``ref``
# (N, 9) keeps each reference unwrapped, wrapped into the box and its image counts, so the
# cell scan needs no rounding. tests/test_swapmc.py checks (a)-(c) by brute force.


@nb.njit(inline="always", cache=True)
def _set_ref(i, xd, ref, box):
    """ref_i := x_i: columns 0-2 the unwrapped reference, 3-5 its image in [0, L], 6-8 the
    image counts m (float integers), ref = wrapped + L m."""
    for k in range(3):
        x = xd[i, k]
        m = math.floor(x / box[k])
        ref[i, k] = x
        ref[i, 3 + k] = x - box[k] * m
        ref[i, 6 + k] = m


@nb.njit(inline="always", cache=True)
def _cell_of(i, ref, box, ncell3, d):
    """Cell of the wrapped reference of i (columns 3-5 of ``ref``)."""
    nx, ny, nz = ncell3[0], ncell3[1], ncell3[2]
    cx = min(int(ref[i, 3] / box[0] * nx), nx - 1)
    cy = min(int(ref[i, 4] / box[1] * ny), ny - 1)
    cz = min(int(ref[i, 5] / box[2] * nz), nz - 1) if d == 3 else 0
    return (cz * ny + cy) * nx + cx


@nb.njit(inline="always", cache=True)
def _wrap_cell(k, n):
    """Neighbour cell index k (k in [-1, n]) wrapped into [0, n) and the image it lies in (-1, 0, 1)."""
    if k < 0:
        return k + n, -1.0
    if k >= n:
        return k - n, 1.0
    return k, 0.0


@nb.njit(cache=True)
def _collect(i, ref, box, d, rc2, ncell3, cmem, ccnt, out, osh):
    """Indices j != i with |ref_i - ref_j| < rc (min image) into ``out`` and their image shifts
    L * round((ref_i - ref_j) / L) into ``osh``; returns their number."""
    Lx, Ly, Lz = box[0], box[1], box[2]
    iLx, iLy, iLz = 1.0 / Lx, 1.0 / Ly, 1.0 / Lz
    nx, ny, nz = ncell3[0], ncell3[1], ncell3[2]
    px, py, pz = ref[i, 0], ref[i, 1], ref[i, 2]
    cnt = 0
    if nx == 0:  # box too small for 3 cells per dimension: all pairs
        for j in range(ref.shape[0]):
            if j != i:
                dx = px - ref[j, 0]
                dy = py - ref[j, 1]
                dz = pz - ref[j, 2]
                sx = Lx * math.floor(dx * iLx + 0.5)
                sy = Ly * math.floor(dy * iLy + 0.5)
                sz = Lz * math.floor(dz * iLz + 0.5)
                dx -= sx
                dy -= sy
                dz -= sz
                if dx * dx + dy * dy + dz * dz < rc2:
                    out[cnt] = j
                    osh[cnt, 0] = sx
                    osh[cnt, 1] = sy
                    osh[cnt, 2] = sz
                    cnt += 1
        return cnt
    # NOTE: cell mode works on the wrapped references: the image of a neighbour follows from
    # the wrap of its cell index (cells >= rc, >= 3 per dimension), so no rounding per
    # candidate (3.4x faster than minimum-image arithmetic on unwrapped references). The shift
    # L (m_i - m_j + f) is the same float as L round((ref_i - ref_j) / L) for every listed pair.
    c = _cell_of(i, ref, box, ncell3, d)
    cx = c % nx
    cy = (c // nx) % ny
    cz = c // (nx * ny)
    wx, wy, wz = ref[i, 3], ref[i, 4], ref[i, 5]
    mx, my, mz = ref[i, 6], ref[i, 7], ref[i, 8]
    zr = 1 if d == 3 else 0
    for oz in range(-zr, zr + 1):
        kz, fz = _wrap_cell(cz + oz, nz)
        for oy in range(-1, 2):
            ky, fy = _wrap_cell(cy + oy, ny)
            for ox in range(-1, 2):
                kx, fx = _wrap_cell(cx + ox, nx)
                cc = (kz * ny + ky) * nx + kx
                ox_ = fx * Lx
                oy_ = fy * Ly
                oz_ = fz * Lz
                for q in range(ccnt[cc]):
                    j = cmem[cc, q]
                    dx = wx - ref[j, 3] - ox_
                    dy = wy - ref[j, 4] - oy_
                    dz = wz - ref[j, 5] - oz_
                    if dx * dx + dy * dy + dz * dz < rc2 and j != i:
                        out[cnt] = j
                        osh[cnt, 0] = Lx * (mx - ref[j, 6] + fx)
                        osh[cnt, 1] = Ly * (my - ref[j, 7] + fy)
                        osh[cnt, 2] = Lz * (mz - ref[j, 8] + fz)
                        cnt += 1
    return cnt


@nb.njit(inline="always", cache=True)
def _drop(i, lst, sh, ln, j):
    """Remove i from the list of j (swap with the last entry)."""
    m = ln[j]
    for r in range(m):
        if lst[j, r] == i:
            lst[j, r] = lst[j, m - 1]
            sh[j, r, 0] = sh[j, m - 1, 0]
            sh[j, r, 1] = sh[j, m - 1, 1]
            sh[j, r, 2] = sh[j, m - 1, 2]
            ln[j] = m - 1
            return


@nb.njit(inline="always", cache=True)
def _within_a(i, q, xd, skin, ref, nbr, nsh):
    """True if entry q of i's list B is within the list-A cutoff (D_i + D_j)/2 + skin (references)."""
    j = nbr[i, q]
    c = 0.5 * (xd[i, 3] + xd[j, 3]) + skin
    dx = ref[i, 0] - ref[j, 0] - nsh[i, q, 0]
    dy = ref[i, 1] - ref[j, 1] - nsh[i, q, 1]
    dz = ref[i, 2] - ref[j, 2] - nsh[i, q, 2]
    return dx * dx + dy * dy + dz * dz < c * c


@nb.njit(inline="always", cache=True)
def _push_a(i, q, nbr, nsh, nba, ash, nna):
    """Append the pair of entry q of i's list B to both lists A (with its image shift).
    Returns False (nothing written) if either list is full."""
    j = nbr[i, q]
    capa = nba.shape[1]
    a, b = nna[i], nna[j]
    if a >= capa or b >= capa:
        return False
    nba[i, a] = j
    nba[j, b] = i
    for t in range(3):
        ash[i, a, t] = nsh[i, q, t]
        ash[j, b, t] = -nsh[i, q, t]
    nna[i] = a + 1
    nna[j] = b + 1
    return True


@nb.njit(cache=True)
def _refresh_a(i, xd, skin, ref, nbr, nsh, nn, nba, ash, nna):
    """Recompute the tight list A of i from its list B: j in A_i <=> |ref_i - ref_j| <
    (D_i + D_j)/2 + skin (symmetric: i is removed from / added to the A lists of others).
    Returns False on overflow (lists then inconsistent: re-initialise)."""
    for q in range(nna[i]):
        _drop(i, nba, ash, nna, nba[i, q])
    nna[i] = 0
    for q in range(nn[i]):
        if _within_a(i, q, xd, skin, ref, nbr, nsh) and not _push_a(i, q, nbr, nsh, nba, ash, nna):
            return False
    return True


@nb.njit(cache=True)
def _grow_a(k, xd, skin, ref, nbr, nsh, nn, nba, ash, nna, mark):
    """k's diameter grew: add to list A of k (and symmetric) the pairs of its list B now within
    (D_k + D_j)/2 + skin that are missing. Entries already there stay (list A of k may so hold
    pairs beyond their cutoff: a superset, harmless, made exact at k's next refresh).
    ``mark`` all -1 on entry and exit. Returns False on overflow (re-initialise)."""
    for q in range(nna[k]):
        mark[nba[k, q]] = 1
    ok = True
    for q in range(nn[k]):
        if mark[nbr[k, q]] < 0 and _within_a(k, q, xd, skin, ref, nbr, nsh):
            if not _push_a(k, q, nbr, nsh, nba, ash, nna):
                ok = False
                break
    for q in range(nna[k]):
        mark[nba[k, q]] = -1
    return ok


@nb.njit(cache=True)
def init_lists(xd, box, d, rc, skin, ncell3, cmem, ccnt, cell, slot, ref, nbr, nsh, nn, nba, ash, nna):
    """References := positions; fill the cell list of references, the lists B (uniform cutoff
    rc) and A (pair cutoff D_ij + skin) with their image shifts. Returns False if a capacity
    was too small (enlarge and call again)."""
    n = xd.shape[0]
    for i in range(n):
        _set_ref(i, xd, ref, box)
    ccnt[:] = 0
    if ncell3[0] > 0:
        for i in range(n):
            c = _cell_of(i, ref, box, ncell3, d)
            if ccnt[c] >= cmem.shape[1]:
                return False
            cell[i] = c
            slot[i] = ccnt[c]
            cmem[c, ccnt[c]] = i
            ccnt[c] += 1
    tmp = np.empty(n, np.int64)
    tsh = np.empty((n, 3))
    cap = nbr.shape[1]
    for i in range(n):
        m = _collect(i, ref, box, d, rc * rc, ncell3, cmem, ccnt, tmp, tsh)
        if m > cap:
            return False
        for q in range(m):
            nbr[i, q] = tmp[q]
            nsh[i, q, 0] = tsh[q, 0]
            nsh[i, q, 1] = tsh[q, 1]
            nsh[i, q, 2] = tsh[q, 2]
        nn[i] = m
    nna[:] = 0
    for i in range(n):
        for q in range(nn[i]):
            if nbr[i, q] > i and _within_a(i, q, xd, skin, ref, nbr, nsh):
                if not _push_a(i, q, nbr, nsh, nba, ash, nna):
                    return False
    return True


@nb.njit(cache=True)
def _refresh(i, xd, box, d, rc, skin, ncell3, cmem, ccnt, cell, slot, ref, nbr, nsh, nn, nba, ash, nna,
             tmp, tsh, mark):
    """ref_i := x_i and recompute i's lists B and A (and i's entries in other lists).
    ``mark`` (N, int64) must be all -1 on entry and is left so. Returns False on overflow
    (lists then inconsistent: re-initialise)."""
    _set_ref(i, xd, ref, box)
    if ncell3[0] > 0:
        c = _cell_of(i, ref, box, ncell3, d)
        c0 = cell[i]
        if c != c0:
            if ccnt[c] >= cmem.shape[1]:
                return False
            s0 = slot[i]
            last = cmem[c0, ccnt[c0] - 1]
            cmem[c0, s0] = last
            slot[last] = s0
            ccnt[c0] -= 1
            cell[i] = c
            slot[i] = ccnt[c]
            cmem[c, ccnt[c]] = i
            ccnt[c] += 1
    m = _collect(i, ref, box, d, rc * rc, ncell3, cmem, ccnt, tmp, tsh)
    cap = nbr.shape[1]
    if m > cap:
        return False
    # NOTE: only the lists of neighbours that enter or leave (or whose image shift changed,
    # possible only for very large steps) are edited: most of them stay (2-3x cheaper than
    # dropping and re-adding i everywhere)
    for q in range(nn[i]):
        mark[nbr[i, q]] = q
    ok = True
    for q in range(m):
        j = tmp[q]
        r = mark[j]
        if r >= 0:
            mark[j] = -2  # stays
            if (nsh[i, r, 0] != tsh[q, 0] or nsh[i, r, 1] != tsh[q, 1] or nsh[i, r, 2] != tsh[q, 2]):
                for t in range(nn[j]):
                    if nbr[j, t] == i:
                        for k in range(3):
                            nsh[j, t, k] = -tsh[q, k]
                        break
        else:  # enters
            if nn[j] >= cap:
                ok = False
                break
            nbr[j, nn[j]] = i
            for k in range(3):
                nsh[j, nn[j], k] = -tsh[q, k]
            nn[j] += 1
    for q in range(nn[i]):
        j = nbr[i, q]
        if mark[j] >= 0 and ok:  # leaves
            _drop(i, nbr, nsh, nn, j)
        mark[j] = -1
    if not ok:
        for q in range(m):
            mark[tmp[q]] = -1
        return False
    for q in range(m):
        nbr[i, q] = tmp[q]
        for k in range(3):
            nsh[i, q, k] = tsh[q, k]
    nn[i] = m
    return _refresh_a(i, xd, skin, ref, nbr, nsh, nn, nba, ash, nna)


@nb.njit(inline="always", cache=True)
def _clash_list(xd, i, px, py, pz, Di, skip, lst, sh, ln):
    """True if a sphere of diameter Di at (px, py, pz) overlaps a particle of list ``lst[i]``
    other than ``skip``. Separations use the stored image shifts (no rounding in the loop:
    2x faster, and bitwise the same numbers as a minimum-image computation)."""
    for q in range(ln[i]):
        j = lst[i, q]
        dx = px - xd[j, 0] - sh[i, q, 0]
        dy = py - xd[j, 1] - sh[i, q, 1]
        dz = pz - xd[j, 2] - sh[i, q, 2]
        s = 0.5 * (Di + xd[j, 3])
        if dx * dx + dy * dy + dz * dz < s * s and j != skip:
            return True
    return False


@nb.njit(cache=True)
def _clash_all(xd, Lx, Ly, Lz, iLx, iLy, iLz, i, px, py, pz, Di):
    for j in range(xd.shape[0]):
        if j == i:
            continue
        dx = _mi(px - xd[j, 0], Lx, iLx)
        dy = _mi(py - xd[j, 1], Ly, iLy)
        dz = _mi(pz - xd[j, 2], Lz, iLz)
        s = 0.5 * (Di + xd[j, 3])
        if dx * dx + dy * dy + dz * dz < s * s:
            return True
    return False


def swap_order(diameters, window):
    """Arrays of the restricted swap for a diameter assignment: ``order`` (particles sorted by
    (D, index): canonical, so the chain never depends on how it was reached), ``rank`` (its
    inverse), and per rank r the partner window [wlo[r], whi[r]) = the ranks whose diameter
    differs from D_(r) by less than ``window``, and the tie group [glo[r], ghi[r])."""
    D = np.asarray(diameters, dtype=np.float64)
    n = len(D)
    order = np.lexsort((np.arange(n), D)).astype(np.int64)
    rank = np.empty(n, np.int64)
    rank[order] = np.arange(n)
    sd = D[order]
    wlo = np.searchsorted(sd, sd - window, side="right").astype(np.int64)
    whi = np.searchsorted(sd, sd + window, side="left").astype(np.int64)
    glo = np.searchsorted(sd, sd, side="left").astype(np.int64)
    ghi = np.searchsorted(sd, sd, side="right").astype(np.int64)
    return order, rank, wlo, whi, glo, ghi


@nb.njit(inline="always", cache=True)
def _bubble(i, order, rank, g0, g1):
    """Move particle i within its tie group [g0, g1) of ``order`` to its index-sorted place."""
    p = rank[i]
    while p > g0 and order[p - 1] > i:
        k = order[p - 1]
        order[p] = k
        rank[k] = p
        p -= 1
    while p < g1 - 1 and order[p + 1] < i:
        k = order[p + 1]
        order[p] = k
        rank[k] = p
        p += 1
    order[p] = i
    rank[i] = p


@nb.njit(cache=True)
def _swap_ranks(i, j, order, rank, glo, ghi):
    """i and j exchanged (different) diameters: exchange their ranks, then restore the index
    order inside the two tie groups (O(group size))."""
    ri, rj = rank[i], rank[j]
    order[ri] = j
    rank[j] = ri
    order[rj] = i
    rank[i] = rj
    _bubble(i, order, rank, glo[rj], ghi[rj])
    _bubble(j, order, rank, glo[ri], ghi[ri])


@nb.njit(cache=True)
def run_moves(xd, box, d, rng, n_moves, delta, swap_fraction, skin, rc, ncell3, cmem, ccnt, cell, slot,
              ref, nbr, nsh, nn, nba, ash, nna, counts, restricted, order, rank, wlo, whi,
              glo, ghi):
    """Attempt ``n_moves`` moves. ``counts`` (int64, 5) accumulates
    [displacements tried, accepted, swaps tried, accepted, list refreshes].
    The lists must satisfy the invariants above on entry (see `init_lists`).

    ``restricted``: swaps pair a uniformly random particle i with a uniformly random partner j
    among the particles whose diameter differs from D_i by less than the window (see
    `swap_order`, which builds ``order``/``rank`` -- the canonical (D, index) ordering, kept
    up to date here -- and the per-rank partner windows ``wlo``/``whi`` and tie groups
    ``glo``/``ghi``). The number of partners depends on the diameter value only and the
    diameter multiset is conserved, so the pair {i, j} is proposed with the same probability
    (1/N)(1/c(D_i) + 1/c(D_j)) before and after the exchange: a symmetric proposal.

    Returns (moves done, status). status 0: all done. status 1: a list overflowed while
    refreshing before a move was decided; that move was undone (RNG rewound), so the caller
    enlarges the lists, re-initialises them and continues. status 2: overflow after a move
    was completed (the move stands): re-initialise and continue.
    """
    n = xd.shape[0]
    Lx, Ly, Lz = box[0], box[1], box[2]
    iLx, iLy, iLz = 1.0 / Lx, 1.0 / Ly, 1.0 / Lz
    half2 = 0.25 * skin * skin
    tmp = np.empty(n, np.int64)
    tsh = np.empty((n, 3))
    mark = np.full(n, -1, np.int64)
    s0, s1, s2, s3 = rng[0], rng[1], rng[2], rng[3]
    dz = 0.0
    n_disp = 0
    n_dacc = 0
    n_swap = 0
    n_sacc = 0
    n_ref = 0
    status = 0
    done = 0
    for _ in range(n_moves):
        r0, r1, r2, r3 = s0, s1, s2, s3
        u, s0, s1, s2, s3 = _xo(s0, s1, s2, s3)
        if u >= swap_fraction:
            # ---- displacement
            u, s0, s1, s2, s3 = _xo(s0, s1, s2, s3)
            i = min(int(u * n), n - 1)
            u, s0, s1, s2, s3 = _xo(s0, s1, s2, s3)
            dx = (2.0 * u - 1.0) * delta
            u, s0, s1, s2, s3 = _xo(s0, s1, s2, s3)
            dy = (2.0 * u - 1.0) * delta
            if d == 3:
                u, s0, s1, s2, s3 = _xo(s0, s1, s2, s3)
                dz = (2.0 * u - 1.0) * delta
            px = xd[i, 0] + dx
            py = xd[i, 1] + dy
            pz = xd[i, 2] + dz
            ex = px - ref[i, 0]
            ey = py - ref[i, 1]
            ez = pz - ref[i, 2]
            use_list = True
            if ex * ex + ey * ey + ez * ez > half2:
                n_ref += 1
                if not _refresh(i, xd, box, d, rc, skin, ncell3, cmem, ccnt, cell, slot, ref, nbr, nsh, nn,
                                nba, ash, nna, tmp, tsh, mark):
                    s0, s1, s2, s3 = r0, r1, r2, r3
                    status = 1
                    break
                use_list = dx * dx + dy * dy + dz * dz <= half2
            n_disp += 1
            if use_list:
                bad = _clash_list(xd, i, px, py, pz, xd[i, 3], -1, nba, ash, nna)
            else:
                bad = _clash_all(xd, Lx, Ly, Lz, iLx, iLy, iLz, i, px, py, pz, xd[i, 3])
            if not bad:
                xd[i, 0] = px
                xd[i, 1] = py
                xd[i, 2] = pz
                n_dacc += 1
                if not use_list:  # stepped further than skin/2: restore invariant (a)
                    n_ref += 1
                    if not _refresh(i, xd, box, d, rc, skin, ncell3, cmem, ccnt, cell, slot, ref, nbr, nsh,
                                    nn, nba, ash, nna, tmp, tsh, mark):
                        done += 1
                        status = 2
                        break
        else:
            # ---- swap
            n_swap += 1
            u, s0, s1, s2, s3 = _xo(s0, s1, s2, s3)
            i = min(int(u * n), n - 1)
            if restricted:
                ri = rank[i]
                c = whi[ri] - wlo[ri] - 1  # partners of i (its own rank excluded)
                if c <= 0:
                    done += 1
                    continue
                u, s0, s1, s2, s3 = _xo(s0, s1, s2, s3)
                q = wlo[ri] + min(int(u * c), c - 1)
                if q >= ri:
                    q += 1
                j = order[q]
            else:
                u, s0, s1, s2, s3 = _xo(s0, s1, s2, s3)
                j = min(int(u * (n - 1)), n - 2)
                if j >= i:
                    j += 1
            Di = xd[i, 3]
            Dj = xd[j, 3]
            if Di == Dj:
                n_sacc += 1
                done += 1
                continue
            k = i if Dj > Di else j  # receives the larger diameter
            other = j if k == i else i
            Dbig = Dj if k == i else Di
            # NOTE: list A of k first: its near neighbours are where a clash is likely, so most
            # rejected swaps (>90 % at phi = 0.55) stop early; an accepted one scans list B too
            px, py, pz = xd[k, 0], xd[k, 1], xd[k, 2]
            if not (_clash_list(xd, k, px, py, pz, Dbig, other, nba, ash, nna)
                    or _clash_list(xd, k, px, py, pz, Dbig, other, nbr, nsh, nn)):
                xd[i, 3] = Dj
                xd[j, 3] = Di
                n_sacc += 1
                if restricted:
                    _swap_ranks(i, j, order, rank, glo, ghi)
                # the pair cutoffs of k in list A grew: add its new pairs. Those of the other
                # particle shrank: its list stays a superset (harmless: decisions are exact)
                # and is made exact at its next refresh
                if not _grow_a(k, xd, skin, ref, nbr, nsh, nn, nba, ash, nna, mark):
                    done += 1
                    status = 2
                    break
        done += 1
    rng[0], rng[1], rng[2], rng[3] = s0, s1, s2, s3
    counts[0] += n_disp
    counts[1] += n_dacc
    counts[2] += n_swap
    counts[3] += n_sacc
    counts[4] += n_ref
    return done, status


# --------------------------------------------------------------------------- measurements
@nb.njit(cache=True)
def gap_histogram(xd, box, nbr, nn, xi_max, hist):
    """Add to ``hist`` (nbins) the pairs (i < j) by reduced gap xi = r_ij / sigma_ij - 1 in
    [0, xi_max). The list must be valid (cutoff >= D_max(1 + xi_max) + its displacement bound
    is guaranteed by the driver, which rebuilds first). Returns the number of overlapping
    pairs (xi < 0), which must be 0."""
    nb_ = hist.shape[0]
    scale = nb_ / xi_max
    Lx, Ly, Lz = box[0], box[1], box[2]
    iLx, iLy, iLz = 1.0 / Lx, 1.0 / Ly, 1.0 / Lz
    bad = 0
    for i in range(xd.shape[0]):
        for q in range(nn[i]):
            j = nbr[i, q]
            if j <= i:
                continue
            dx = _mi(xd[i, 0] - xd[j, 0], Lx, iLx)
            dy = _mi(xd[i, 1] - xd[j, 1], Ly, iLy)
            dz = _mi(xd[i, 2] - xd[j, 2], Lz, iLz)
            s = 0.5 * (xd[i, 3] + xd[j, 3])
            xi = math.sqrt(dx * dx + dy * dy + dz * dz) / s - 1.0
            if xi < 0.0:
                bad += 1
            elif xi < xi_max:
                hist[int(xi * scale)] += 1.0
    return bad


@nb.njit(cache=True)
def count_overlaps(xd, box, nbr, nn):
    """Pairs with r < sigma among listed neighbours (the kernel's own check)."""
    h = np.zeros(1)
    return gap_histogram(xd, box, nbr, nn, 1e-300, h)


@nb.njit(cache=True)
def min_gap_ratio(xd, box, nbr, nn):
    """min over listed pairs of r_ij / sigma_ij (> 1 means every pair has room)."""
    Lx, Ly, Lz = box[0], box[1], box[2]
    iLx, iLy, iLz = 1.0 / Lx, 1.0 / Ly, 1.0 / Lz
    best = np.inf
    for i in range(xd.shape[0]):
        for q in range(nn[i]):
            j = nbr[i, q]
            if j <= i:
                continue
            dx = _mi(xd[i, 0] - xd[j, 0], Lx, iLx)
            dy = _mi(xd[i, 1] - xd[j, 1], Ly, iLy)
            dz = _mi(xd[i, 2] - xd[j, 2], Lz, iLz)
            s = 0.5 * (xd[i, 3] + xd[j, 3])
            rr = math.sqrt(dx * dx + dy * dy + dz * dz) / s
            if rr < best:
                best = rr
    return best


@nb.njit(cache=True)
def soft_forces(xd, box, scale, nbr, nn, f):
    """Harmonic soft-sphere forces, V = (1/2)(1 - r/s)^2 for r < s = scale (D_i + D_j)/2.
    Writes ``f`` (N, 3); returns (energy, largest overlap fraction 1 - r/s)."""
    Lx, Ly, Lz = box[0], box[1], box[2]
    iLx, iLy, iLz = 1.0 / Lx, 1.0 / Ly, 1.0 / Lz
    f[:] = 0.0
    e = 0.0
    worst = 0.0
    for i in range(xd.shape[0]):
        for q in range(nn[i]):
            j = nbr[i, q]
            if j <= i:
                continue
            dx = _mi(xd[i, 0] - xd[j, 0], Lx, iLx)
            dy = _mi(xd[i, 1] - xd[j, 1], Ly, iLy)
            dz = _mi(xd[i, 2] - xd[j, 2], Lz, iLz)
            s = 0.5 * scale * (xd[i, 3] + xd[j, 3])
            r2 = dx * dx + dy * dy + dz * dz
            if r2 < s * s:
                r = math.sqrt(r2)
                ov = 1.0 - r / s
                e += 0.5 * ov * ov
                if ov > worst:
                    worst = ov
                fm = ov / (s * max(r, 1e-12))
                f[i, 0] += fm * dx
                f[i, 1] += fm * dy
                f[i, 2] += fm * dz
                f[j, 0] -= fm * dx
                f[j, 1] -= fm * dy
                f[j, 2] -= fm * dz
    return e, worst


@nb.njit(cache=True)
def fire_relax(xd, box, d, scale, tol, max_steps, rc, skin, nbr, nn, ref, dt0, dt_max):
    """FIRE minimisation (Bitzek et al. 2006) of harmonic soft spheres of diameters
    ``scale * D`` until the largest overlap fraction 1 - r/s is below ``tol``.

    The list (cutoff rc >= scale D_max + skin) is rebuilt whenever a particle moved more than
    skin/2. Returns (steps, largest overlap fraction, status): status 0 converged, 1 not
    converged within ``max_steps``, 2 list overflow (enlarge ``nbr`` and call again).
    """
    n = xd.shape[0]
    cap = nbr.shape[1]
    v = np.zeros((n, 3))
    f = np.zeros((n, 3))
    dt = dt0
    alpha = 0.1
    npos = 0
    half2 = 0.25 * skin * skin
    worst = build_list(xd, box, d, rc, nbr, nn, ref)
    if worst > cap:
        return 0, np.inf, 2
    e, ov = soft_forces(xd, box, scale, nbr, nn, f)
    for step in range(max_steps):
        if ov < tol:
            return step, ov, 0
        # velocity Verlet, unit masses
        for i in range(n):
            for k in range(3):
                v[i, k] += 0.5 * dt * f[i, k]
        p = 0.0
        fn = 0.0
        vn = 0.0
        for i in range(n):
            for k in range(3):
                p += f[i, k] * v[i, k]
                fn += f[i, k] * f[i, k]
                vn += v[i, k] * v[i, k]
        if p > 0:
            fv = alpha * math.sqrt(vn / max(fn, 1e-300))
            for i in range(n):
                for k in range(3):
                    v[i, k] = (1 - alpha) * v[i, k] + fv * f[i, k]
            npos += 1
            if npos > 5:
                dt = min(1.1 * dt, dt_max)
                alpha *= 0.99
        else:
            npos = 0
            dt *= 0.5
            alpha = 0.1
            v[:] = 0.0
        need = False
        for i in range(n):
            for k in range(d):
                xd[i, k] += dt * v[i, k]
            ex = xd[i, 0] - ref[i, 0]
            ey = xd[i, 1] - ref[i, 1]
            ez = xd[i, 2] - ref[i, 2]
            if ex * ex + ey * ey + ez * ez > half2:
                need = True
        if need:
            worst = build_list(xd, box, d, rc, nbr, nn, ref)
            if worst > cap:
                return step, np.inf, 2
        e, ov = soft_forces(xd, box, scale, nbr, nn, f)
        for i in range(n):
            for k in range(3):
                v[i, k] += 0.5 * dt * f[i, k]
    return max_steps, ov, 1
