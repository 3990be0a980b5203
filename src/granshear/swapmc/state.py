"""`MCState`: the arrays of one swap-MC chain and the bookkeeping around the numba kernels
(neighbour-list capacity, skin, rebuilds). Positions are kept unwrapped (for the MSD)."""
from __future__ import annotations

import math

import numpy as np

from ..packing import Packing, sphere_volume
from . import kernel as K

__all__ = ["MCState", "DEFAULT_SKIN"]

# NOTE: skin of the Verlet list in units of the mean diameter; benchmarks/bench_swapmc.py
# measured moves/s against it (N = 1000, phi = 0.55): see docs/swapmc.md. The chain does not
# depend on it (tests check this), only the speed does.
DEFAULT_SKIN = 0.5


class MCState:
    """One chain: ``xd`` (N, 4) = unwrapped positions + diameters, the box, the RNG state and
    the Verlet list. Build it with `from_packing`; get a `Packing` back with `packing()`."""

    def __init__(self, xd, box, d, rng_state, skin=DEFAULT_SKIN, check=True):
        self.xd = np.ascontiguousarray(xd, dtype=np.float64)
        self.n = self.xd.shape[0]
        self.d = int(d)
        self.box = np.ones(3)
        self.box[: self.d] = np.asarray(box, dtype=float)[: self.d]
        self.rng = np.array(rng_state, dtype=np.uint64).copy()
        if self.rng.shape != (4,) or not self.rng.any():
            raise ValueError("rng_state must be 4 unsigned 64-bit integers, not all zero")
        self.counts = np.zeros(5, np.int64)
        self._dummy = np.zeros(1, np.int64)
        self.dmax_all = float(self.xd[:, 3].max())
        if check:
            # NOTE: checked first: list capacities below are bounds valid only without overlaps
            if self.min_gap_ratio() < 1.0:
                raise ValueError("the packing has overlapping particles: swap MC needs a hard-sphere "
                                 "state (grow one with granshear.swapmc.grow)")
            self.set_skin(skin)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_packing(cls, packing: Packing, seed=0, rng_state=None, skin=DEFAULT_SKIN, check=True):
        p = packing
        if np.any(p.tilt != 0):
            raise ValueError("swap MC runs in an orthorhombic box only (packing has a non-zero tilt)")
        xd = np.zeros((p.n, 4))
        xd[:, : p.d] = p.positions
        xd[:, 3] = p.diameters
        rs = K.seed_state(seed) if rng_state is None else rng_state
        return cls(xd, p.box, p.d, rs, skin=skin, check=check)

    def packing(self, info=None, wrap=True) -> Packing:
        p = Packing(positions=self.xd[:, : self.d].copy(), diameters=self.xd[:, 3].copy(),
                    box=self.box[: self.d].copy(), d=self.d, info=dict(info or {}))
        return p.wrapped() if wrap else p

    @property
    def positions(self):
        """Unwrapped positions (N, d)."""
        return self.xd[:, : self.d]

    @property
    def diameters(self):
        return self.xd[:, 3]

    @property
    def phi(self) -> float:
        return float(sphere_volume(self.xd[:, 3], self.d).sum() / np.prod(self.box[: self.d]))

    # ------------------------------------------------------------------ neighbour list
    def _bound(self, extent) -> int:
        """Strict bound on the number of hard spheres (diameter >= D_min) whose centres lie in a
        ball of radius extent[0] (len 1) or a box of edges ``extent`` (total volume argument)."""
        r = 0.5 * float(self.xd[:, 3].min())
        vs = math.pi * r * r if self.d == 2 else 4.0 / 3.0 * math.pi * r**3
        if len(extent) == 1:
            R = extent[0] + r
            vc = math.pi * R * R if self.d == 2 else 4.0 / 3.0 * math.pi * R**3
        else:
            vc = float(np.prod(np.asarray(extent) + 2 * r))
        return int(vc / vs) + 1

    def set_skin(self, skin):
        """Choose the skin (cutoff rc = D_max + skin), allocate and initialise the lists."""
        lmin = float(self.box[: self.d].min())
        skin = float(skin)
        # a minimum image is unique only if rc < L/2
        room = 0.5 * (0.5 * lmin - self.dmax_all)  # NOTE: rc + skin < L/2 keeps image shifts fixed
        if room <= 0.01:
            raise ValueError(
                f"box too small for the neighbour list: edge {lmin:.3f} must exceed 2 D_max = "
                f"{2 * self.dmax_all:.3f} (+ skin); use more particles (N = {self.n} here)")
        self.skin = min(skin, 0.98 * room)
        self.rc = self.dmax_all + self.skin
        # NOTE: cells strictly wider than rc (margin against rounding in the cell index)
        nc = np.floor(self.box / (self.rc * (1 + 1e-9))).astype(np.int64)
        if self.d == 2:
            nc[2] = 1
        if np.all(nc[: self.d] >= 3):
            self.ncell3 = nc
            edges = self.box[: self.d] / nc[: self.d] + self.skin
            ccap = min(self.n, self._bound(edges))
        else:
            self.ncell3 = np.zeros(3, np.int64)  # all-pairs mode
            ccap = 1
        ncell = int(np.prod(self.ncell3)) if self.ncell3[0] else 1
        self.ccap = ccap
        self.ncell = ncell
        # NOTE: list capacities start near 2x the mean count and grow on overflow: the kernel
        # then rewinds the interrupted move (RNG included), so growth never alters the chain.
        rho = self.n / np.prod(self.box[: self.d])
        vb = math.pi * self.rc**2 if self.d == 2 else 4.0 / 3.0 * math.pi * self.rc**3
        self.cap_b = min(self.n - 1, int(2.0 * rho * vb) + 16)
        self.cap_a = min(self.n - 1, int(0.8 * rho * vb) + 16)
        self.nn = np.zeros(self.n, np.int64)
        self.nna = np.zeros(self.n, np.int64)
        self.ref = np.zeros((self.n, 9))  # unwrapped reference, wrapped image, image counts
        self.ccnt = np.zeros(ncell, np.int64)
        self.cell = np.zeros(self.n, np.int64)
        self.slot = np.zeros(self.n, np.int64)
        self._alloc()
        self.rebuild()

    def _alloc(self):
        self.nbr = np.zeros((self.n, max(self.cap_b, 1)), np.int32)
        self.nsh = np.zeros((self.n, max(self.cap_b, 1), 3))
        self.nba = np.zeros((self.n, max(self.cap_a, 1)), np.int32)
        self.ash = np.zeros((self.n, max(self.cap_a, 1), 3))
        self.cmem = np.zeros((self.ncell, self.ccap), np.int32)

    def rebuild(self, grow=False):
        """Reset every reference to the current position and rebuild all lists (enlarging the
        capacities first if ``grow``, and as often as needed)."""
        for _ in range(64):
            if grow:
                self.cap_b = min(self.n - 1, int(1.5 * self.cap_b) + 8)
                self.cap_a = min(self.n - 1, int(1.5 * self.cap_a) + 8)
                self.ccap = min(self.n, int(1.5 * self.ccap) + 4)
                self._alloc()
            ok = K.init_lists(self.xd, self.box, self.d, self.rc, self.skin, self.ncell3, self.cmem, self.ccnt,
                              self.cell, self.slot, self.ref, self.nbr, self.nsh, self.nn, self.nba, self.ash,
                              self.nna)
            if ok:
                return
            grow = True
        raise RuntimeError("neighbour lists cannot be built: the state has overlaps")

    def _pairs_within(self, reach):
        """A fresh (temporary) list of all pairs closer than ``reach`` now."""
        cap = min(self.n - 1, self._bound([reach]))
        nbr = np.zeros((self.n, max(cap, 1)), np.int32)
        nn = np.zeros(self.n, np.int64)
        ref = np.zeros((self.n, 3))
        worst = K.build_list(self.xd, self.box, self.d, reach, nbr, nn, ref)
        if worst > nbr.shape[1]:
            raise RuntimeError("the state has overlaps (pair list overflow)")
        return nbr, nn

    # ------------------------------------------------------------------ moves
    def run(self, n_moves: int, delta: float, swap_fraction: float, swap_window=None):
        """Attempt ``n_moves`` moves (kernel.run_moves).

        ``swap_window``: None (or inf) pairs any two particles in a swap; a number Delta > 0
        pairs a random particle only with partners of |D_i - D_j| < Delta (mean diameters),
        a symmetric proposal (see kernel.run_moves)."""
        if not 0 < delta <= 0.25 * float(self.box[: self.d].min()):
            raise ValueError(f"max displacement delta = {delta} must be in (0, L/4]")
        if not 0 <= swap_fraction <= 1:
            raise ValueError(f"swap_fraction must be in [0, 1], got {swap_fraction!r}")
        restricted = swap_window is not None and math.isfinite(swap_window)
        if restricted:
            if not swap_window > 0:
                raise ValueError(f"swap_window must be > 0 (or None: unrestricted), got {swap_window!r}")
            # NOTE: rebuilt from the diameters at every call: the (D, index) order is canonical,
            # so the chain does not depend on how the moves are split into calls
            arrs = K.swap_order(self.xd[:, 3], float(swap_window))
        else:
            arrs = (self._dummy,) * 6
        left = int(n_moves)
        while left > 0:
            done, status = K.run_moves(self.xd, self.box, self.d, self.rng, left, float(delta),
                                       float(swap_fraction), self.skin, self.rc, self.ncell3, self.cmem,
                                       self.ccnt, self.cell, self.slot, self.ref, self.nbr, self.nsh, self.nn,
                                       self.nba, self.ash, self.nna, self.counts, restricted, *arrs)
            left -= done
            if status:
                self.rebuild(grow=True)
        return self

    def gap_histogram(self, xi_max, nbins):
        """Histogram of reduced gaps xi = r/sigma - 1 in [0, xi_max) over all pairs (i < j)."""
        nbr, nn = self._pairs_within(self.dmax_all * (1.0 + xi_max))
        h = np.zeros(int(nbins))
        bad = K.gap_histogram(self.xd, self.box, nbr, nn, float(xi_max), h)
        if bad:
            raise RuntimeError(f"{bad} overlapping pairs found in the hard-sphere state (kernel bug)")
        return h

    def min_gap_ratio(self):
        """min over pairs of r_ij / sigma_ij (>= 1: no overlap)."""
        nbr, nn = self._pairs_within(self.dmax_all * 1.05)
        return float(K.min_gap_ratio(self.xd, self.box, nbr, nn))

    def rng_state(self) -> list:
        return [int(x) for x in self.rng]
