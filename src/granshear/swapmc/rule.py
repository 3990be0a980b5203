"""When is a swap-MC chain in equilibrium: the rules of `equilibrate_until`.

Two rules, named and recorded with every chain (a stored chain is only ever judged, and
resumed, by the rule it was made with):

``legacy`` (no ``rule`` key in the chain's params): production since tau_alpha was first
    measured >= min_tau tau_alpha, optionally (``stationary_sigma``) with Z of the last two
    chunks agreeing within that many combined jackknife errors (`chain.stationarity`).
    Measured failure (docs/swapmc.md, "Equilibration rule"): an aging chain relaxes faster than
    an equilibrium one, so tau_alpha measured while Z still falls is too short and the legacy
    n_tau is overstated; the two-chunk drift test has errors that ignore the correlation of the
    10 jackknife blocks within a chunk shorter than a few tau_alpha.

``settled-v2`` (`SettledRule`): the chain passes when some window of its last chunks (the
    *settled* window, starting at chunk k; the earliest such k is the settling point) has
    1. >= ``min_chunks`` chunks, each of which measured tau_alpha (F_s < 1/e inside it);
    2. no trend of Z: the least-squares slope of Z against time over the window's pressure
       blocks, with a Flyvbjerg-Petersen blocking error (blocks merged in pairs while >=
       ``min_blocks`` remain; the largest standard error over the levels is used), satisfies
       |slope / err| <= the Student-t quantile with (blocks - 2) degrees of freedom at the
       two-sided false-alarm rate of ``trend_sigma`` Gaussian sigma; the coarsest level's blocks
       must last >= ``block_tau`` tau_alpha (else the window is too short to judge);
    3. >= ``min_tau`` tau_alpha after the settling point: window sweeps / tau_ref, tau_ref the
       largest tau_alpha of the window's chunks;
    4. tau_alpha of the last chunk within a factor ``tau_factor`` of the earlier estimate (the
       geometric mean of the window's other chunks): tau_alpha no longer growing (no aging).
    Chunks are planned ``chunk_tau`` tau_alpha long (so each sees F_s fall below 1/e with
    room, max_lag = half a chunk); a chunk that does not is followed by one twice as long.

``settled-eos-v1`` (`EOSRule`): settled-v2, and the settled window's Z agrees with an equilibrium
    Z measured by *bracketing* (`granshear.swapmc.bracket`: chains that approached phi from below
    and from above agree) within ``eos_sigma`` combined errors; the window's error is the larger of
    the blocking error and the scatter of its chunks' Z over sqrt(chunks). Why: at phi >= 0.64
    (N = 1000) Z is correlated over longer than the settled-v2 blocks, and chains from below passed
    settled-v2 while still 0.6-1.4 above the bracketed value (docs/swapmc.md, "Bracketing"). A
    window that disagrees is refused ("still aging"); the chain runs on and a later window may pass.

`judge` returns a `Verdict`: passed, the reasons it was refused, and the numbers (settled at
sweep X, n_tau after settling, Z slope +- error, tau_alpha of the last chunk against before).
Time in sweeps (N attempted moves).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Callable, ClassVar, Optional

import numpy as np

__all__ = ["SettledRule", "EOSRule", "Verdict", "Trend", "resolve_rule", "blocked_trend", "chunk_blocks", "judge", "RULES"]

#: the rule names; "legacy" is the rule of chains stored without a ``rule`` parameter
RULES = ("legacy", "settled-v2", "settled-eos-v1")


def _num(x, name, lo, hi, lo_open=True, hi_open=False):
    ok = not isinstance(x, bool) and isinstance(x, (int, float, np.integer, np.floating)) and math.isfinite(x)
    if ok:
        ok = (x > lo if lo_open else x >= lo) and (x < hi if hi_open else x <= hi)
    if not ok:
        rng = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
        raise ValueError(f"{name} must be a finite number in {rng}, got {x!r}")
    return float(x)


def _int(x, name, lo, hi):
    if isinstance(x, bool) or not isinstance(x, (int, np.integer)) or not lo <= x <= hi:
        raise ValueError(f"{name} must be an integer in [{lo}, {hi}], got {x!r}")
    return int(x)


@dataclass(frozen=True)
class SettledRule:
    """The ``settled-v2`` equilibration rule (module docstring); defaults justified in
    docs/swapmc.md, "Equilibration rule".

    trend_sigma : allowed Z trend, as a Gaussian two-sided significance (2: false-alarm rate
        0.046 per judged window for uncorrelated blocks), converted to a Student-t threshold.
        NOTE: a false alarm costs one more chunk, an aging chain passed costs the result; hence 2
    min_chunks : chunks in the settled window (>= 3)
    min_blocks : pressure blocks kept at the coarsest blocking level (>= 4: >= 2 dof)
    block_tau : the coarsest level's blocks must last at least this many tau_alpha
    tau_factor : allowed ratio of tau_alpha of the last chunk to the earlier estimate, either way
    chunk_tau : planned chunk length in tau_alpha (> 2: F_s is measured up to half a chunk)
    """

    trend_sigma: float = 2.0
    min_chunks: int = 3
    min_blocks: int = 6
    block_tau: float = 1.0
    tau_factor: float = 1.5
    chunk_tau: float = 3.0
    name: ClassVar[str] = "settled-v2"

    def validate(self) -> "SettledRule":
        _num(self.trend_sigma, "trend_sigma (allowed Z trend in Gaussian sigma)", 0.0, 10.0)
        _int(self.min_chunks, "min_chunks (chunks in the settled window)", 3, 1000)
        _int(self.min_blocks, "min_blocks (pressure blocks at the coarsest level)", 4, 10_000)
        _num(self.block_tau, "block_tau (tau_alpha per block at the coarsest level)", 0.0, 100.0)
        _num(self.tau_factor, "tau_factor (allowed tau_alpha ratio, last chunk / earlier)", 1.0, 100.0)
        _num(self.chunk_tau, "chunk_tau (chunk length in tau_alpha; F_s is measured to half a chunk)", 2.0, 1000.0)
        return self

    @property
    def false_alarm(self) -> float:
        """Two-sided tail probability of ``trend_sigma`` for a Gaussian."""
        return math.erfc(self.trend_sigma / math.sqrt(2.0))

    def params(self) -> dict:
        """What a chain records as its ``rule`` parameter."""
        return dict(name=self.name, **{k: v for k, v in asdict(self).items()})

    @classmethod
    def from_params(cls, p: dict) -> "SettledRule":
        p = dict(p)
        if p.pop("name", cls.name) != cls.name:
            raise ValueError(f"rule parameters are not those of {cls.name!r}: {p!r}")
        unknown = sorted(set(p) - set(cls.__dataclass_fields__))
        if unknown:
            raise ValueError(f"unknown {cls.name} rule parameters {unknown}")
        return cls(**p).validate()


@dataclass(frozen=True)
class EOSRule(SettledRule):
    """The ``settled-eos-v1`` rule (module docstring): `SettledRule`'s conditions and the settled
    window's Z within ``eos_sigma`` combined errors of ``z_eq`` +- ``z_eq_err``, the equilibrium Z
    at this (N, d, phi, swap window, size distribution) measured by bracketing
    (`granshear.swapmc.bracket.bracket`; tabulated in `granshear.swapmc.eos`).

    z_eq, z_eq_err : the bracketed equilibrium Z and its error (> 0, >= 0)
    eos_sigma : allowed |Z_window - z_eq| in combined errors (two-sided)
    """

    z_eq: float = float("nan")
    z_eq_err: float = float("nan")
    eos_sigma: float = 2.0
    name: ClassVar[str] = "settled-eos-v1"

    def validate(self) -> "EOSRule":
        super().validate()
        _num(self.z_eq, "z_eq (the bracketed equilibrium Z = beta P / rho; granshear.swapmc.eos)", 1.0, 1e6, lo_open=False)
        _num(self.z_eq_err, "z_eq_err (error of the bracketed equilibrium Z)", 0.0, 1e6, lo_open=False)
        _num(self.eos_sigma, "eos_sigma (allowed |Z - z_eq| in combined errors)", 0.0, 10.0)
        return self


def resolve_rule(rule) -> Optional[SettledRule]:
    """None or 'legacy' -> None (the legacy rule); 'settled-v2' -> its defaults; a `SettledRule`
    or `EOSRule` (validated) or its ``params()`` dict -> that rule. 'settled-eos-v1' needs its
    z_eq: pass an `EOSRule` (e.g. `granshear.swapmc.eos.eos_rule`) or its params."""
    if rule is None or (isinstance(rule, str) and rule == "legacy"):
        return None
    if isinstance(rule, str):
        if rule == SettledRule.name:
            return SettledRule()
        if rule == EOSRule.name:
            raise ValueError("rule 'settled-eos-v1' needs the bracketed equilibrium Z: pass EOSRule(z_eq=..., "
                             "z_eq_err=...) or granshear.swapmc.eos.eos_rule(n, d, phi, swap_window)")
        raise ValueError(f"rule must be one of {list(RULES)}, a SettledRule or its params() dict, got {rule!r}")
    if isinstance(rule, SettledRule):
        return rule.validate()
    if isinstance(rule, dict):
        if rule.get("name") == EOSRule.name:
            return EOSRule.from_params(rule)
        return SettledRule.from_params(rule)
    raise ValueError(f"rule must be one of {list(RULES)}, a SettledRule or its params() dict, got {rule!r}")


# ------------------------------------------------------------------ the trend test
@dataclass
class Trend:
    """Least-squares slope of Z over a window with its blocking error.

    slope, err : dZ/dt (per sweep) and its standard error at the level with the largest error
    t : slope / err; threshold : the Student-t quantile it is compared with; dof = blocks - 2
    blocks, block_sweeps : number and mean length of the blocks of that level
    coarsest_block_sweeps : mean block length of the coarsest level kept
    span : window length (sweeps); levels : (blocks, err) per blocking level
    mean_err : blocking error of the window's mean value (the largest over the levels of the
        groups' standard deviation / sqrt(groups))
    """

    slope: float
    err: float
    t: float
    threshold: float
    dof: int
    blocks: int
    block_sweeps: float
    coarsest_block_sweeps: float
    span: float
    levels: list = field(default_factory=list)
    mean_err: float = float("nan")

    @property
    def ok(self) -> bool:
        return bool(abs(self.t) <= self.threshold)


def _groups(start, end, span_min):
    """Consecutive fine blocks grouped so that each group lasts >= span_min (a short tail joins
    the previous group)."""
    out, cur, t0 = [], [], None
    for i in range(len(start)):
        if not cur:
            t0 = start[i]
        cur.append(i)
        if end[i] - t0 >= span_min * (1 - 1e-12):
            out.append(cur)
            cur = []
    if cur:
        if out:
            out[-1] = out[-1] + cur
        else:
            out.append(cur)
    return out


def blocked_trend(start, end, value, sigma: float, min_blocks: int = 6) -> Optional[Trend]:
    """The trend of a block series: fine blocks ``[start_i, end_i)`` (time order, contiguous);
    ``value`` either a callable, value(indices) = the estimate over a group of fine blocks (for
    Z: the fit of their summed gap histograms), or an array of the fine blocks' values (a group
    then takes their duration-weighted mean).

    Level 0 groups nothing; level k groups fine blocks into groups lasting >= 2^k times the
    longest fine block (Flyvbjerg & Petersen, J. Chem. Phys. 91, 461 (1989): merging in pairs).
    Levels are kept while they have >= ``min_blocks`` groups. At each level the ordinary
    least-squares slope of value against the group's mid time has the standard error from the
    residuals (blocks taken as independent); correlated blocks make the fine levels' errors
    too small, so the largest error over the levels is used, with the Student-t threshold of
    that level's (groups - 2) degrees of freedom at the two-sided tail of ``sigma`` Gaussian
    sigma. None if even level 0 has fewer than ``min_blocks`` blocks.
    """
    from scipy.special import stdtrit

    start = np.asarray(start, float)
    end = np.asarray(end, float)
    if not callable(value):
        v = np.asarray(value, float)
        w = end - start

        def value_of(first):  # (group means by the groups' first indices)
            return np.add.reduceat(v * w, first) / np.add.reduceat(w, first)
    else:
        def value_of(first):
            bounds = list(first[1:]) + [len(start)]
            return np.array([value(list(range(a, b))) for a, b in zip(first, bounds)], float)
    if len(start) < min_blocks:
        return None
    base = float(np.max(end - start))
    p = math.erfc(sigma / math.sqrt(2.0))
    levels, best, span_min, mean_err = [], None, 0.0, 0.0
    while True:
        groups = _groups(start, end, span_min) if span_min > 0 else [[i] for i in range(len(start))]
        m = len(groups)
        if m < min_blocks:
            break
        first = np.array([g[0] for g in groups])
        tm = np.array([0.5 * (start[g[0]] + end[g[-1]]) for g in groups])
        z = value_of(first)
        if not np.all(np.isfinite(z)):
            break
        tc = tm - tm.mean()
        sxx = float(tc @ tc)
        slope = float(tc @ (z - z.mean()) / sxx)
        res = z - z.mean() - slope * tc
        err = math.sqrt(float(res @ res) / (m - 2) / sxx)
        bl = float(np.mean([end[g[-1]] - start[g[0]] for g in groups]))
        levels.append((m, err, bl))
        mean_err = max(mean_err, float(np.std(z, ddof=1) / math.sqrt(m)))
        if best is None or err > best[1]:
            best = (slope, err, m, bl)
        span_min = (2.0 * span_min) if span_min > 0 else 2.0 * base
    if best is None:
        return None
    slope, err, m, bl = best
    thr = float(stdtrit(m - 2, 1.0 - p / 2.0))
    tval = slope / err if err > 0 else (0.0 if slope == 0 else math.copysign(math.inf, slope))
    return Trend(slope=slope, err=err, t=float(tval), threshold=thr, dof=m - 2, blocks=m, block_sweeps=bl,
                 coarsest_block_sweeps=levels[-1][2], span=float(end[-1] - start[0]),
                 levels=[(a, b) for a, b, _ in levels], mean_err=mean_err)


def chunk_blocks(sweeps: int, gap_hist, gap_counts, offset: int) -> dict:
    """The pressure blocks of one chunk on the chain's time axis (a `SwapMCResult`'s ``sweeps``,
    ``gap_hist``, ``gap_counts``): block b holds the gap histograms sampled in production sweeps
    (b L, (b + 1) L] of the chunk, L = ceil(sweeps / n_blocks) (as `driver.equilibrate` fills
    them); ``offset`` = chain sweeps before the chunk's production. Empty blocks are dropped."""
    hist = np.asarray(gap_hist, float)
    cnt = np.asarray(gap_counts, float)
    nb = hist.shape[0]
    L = int(math.ceil(sweeps / nb))
    s = offset + L * np.arange(nb)
    e = np.minimum(s + L, offset + sweeps)
    keep = cnt > 0
    return dict(start=s[keep], end=e[keep], hist=hist[keep], counts=cnt[keep])


# ------------------------------------------------------------------ the verdict
@dataclass
class Verdict:
    """Why a chain passed the ``settled-v2`` rule or was refused.

    passed, reasons : the verdict and, when refused, why (one line per failed condition)
    settled_chunk, settled_sweep : first chunk of the settled window and the chain sweep
        (tuning included) at which its production starts; None if Z never settled
    window_sweeps, n_tau : production sweeps of the window and n_tau = window_sweeps / tau_alpha
    tau_alpha : tau_ref, the largest tau_alpha of the window's chunks
    tau_last, tau_earlier, tau_ratio : tau_alpha of the last chunk, the geometric mean of the
        window's other chunks, their ratio
    trend : the `Trend` of Z over the window (z_slope per sweep = trend.slope)
    z, z_err : Z of the window (the contact fit of all its gap histograms) and its blocking error
        (`Trend.mean_err`); the equilibrium estimate once passed
    z_chunks_err : the larger of z_err and the scatter of the window's chunk Z / sqrt(chunks)
    z_eos_sigma : (settled-eos-v1) (z - z_eq) / hypot(z_chunks_err, z_eq_err); None otherwise
    """

    passed: bool
    reasons: list
    settled_chunk: Optional[int] = None
    settled_sweep: Optional[int] = None
    window_sweeps: int = 0
    n_tau: float = 0.0
    tau_alpha: float = float("nan")
    tau_last: float = float("nan")
    tau_earlier: float = float("nan")
    tau_ratio: float = float("nan")
    trend: Optional[Trend] = None
    rule: dict = field(default_factory=dict)
    z: float = float("nan")
    z_err: float = float("nan")
    z_chunks_err: float = float("nan")
    z_eos_sigma: Optional[float] = None

    @property
    def message(self) -> str:
        tr = self.trend
        zs = "" if tr is None else (
            f"Z slope {tr.slope * self.tau_alpha:+.3g} +- {tr.err * self.tau_alpha:.2g} per tau_alpha "
            f"(t = {tr.t:+.2f}, allowed {tr.threshold:.2f} at {tr.dof} dof, {tr.blocks} blocks of "
            f"{tr.block_sweeps:.3g} sweeps)")
        if self.passed:
            eos = "" if self.z_eos_sigma is None else (
                f" ({self.z_eos_sigma:+.2f} sigma from the bracketed z_eq = {self.rule.get('z_eq'):.3f} +- "
                f"{self.rule.get('z_eq_err'):.2g}, chunk-scatter error {self.z_chunks_err:.2g})")
            return (f"settled at sweep {self.settled_sweep} (chunk {self.settled_chunk}): {self.n_tau:.2f} tau_alpha "
                    f"after settling (tau_alpha = {self.tau_alpha:.4g} sweeps), Z = {self.z:.3f} +- {self.z_err:.2g}"
                    f"{eos}, {zs}; tau_alpha of the last chunk "
                    f"{self.tau_last:.4g} vs {self.tau_earlier:.4g} before (x{self.tau_ratio:.2f})")
        return "; ".join(self.reasons) + (f" [{zs}]" if zs and not any("Z trend" in r for r in self.reasons) else "")

    def scalars(self) -> dict:
        def c(v):
            return None if isinstance(v, float) and not math.isfinite(v) else v

        tr = self.trend
        out = dict(passed=self.passed, reasons=list(self.reasons), settled_chunk=self.settled_chunk,
                   settled_sweep=self.settled_sweep, window_sweeps=self.window_sweeps, n_tau=c(self.n_tau),
                   tau_alpha=c(self.tau_alpha), tau_last=c(self.tau_last), tau_earlier=c(self.tau_earlier),
                   tau_ratio=c(self.tau_ratio), rule=self.rule, z=c(self.z), z_err=c(self.z_err),
                   z_chunks_err=c(self.z_chunks_err), z_eos_sigma=c(self.z_eos_sigma))
        if tr is not None:
            out.update(z_slope=c(tr.slope), z_slope_err=c(tr.err), z_trend_t=c(tr.t),
                       z_trend_threshold=c(tr.threshold), z_trend_dof=tr.dof, z_trend_blocks=tr.blocks,
                       z_trend_block_sweeps=c(tr.block_sweeps))
        return out


def _window(k, chunks, blocks, rule, min_tau, z_of, chunk_z):
    """Evaluate the window chunks[k:]: (Verdict or None if it has a chunk without tau_alpha);
    ``chunk_z``: Z of each chunk (its own gap histograms)."""
    win = chunks[k:]
    taus = np.array([c["tau_alpha"] for c in win], float)
    if not np.all(np.isfinite(taus)):
        return None
    tau_ref = float(taus.max())
    start = np.concatenate([b["start"] for b in blocks[k:]])
    end = np.concatenate([b["end"] for b in blocks[k:]])
    hist = np.concatenate([b["hist"] for b in blocks[k:]])
    cnt = np.concatenate([b["counts"] for b in blocks[k:]])
    tr = blocked_trend(start, end, lambda g: z_of(hist[g].sum(0), cnt[g].sum()), rule.trend_sigma, rule.min_blocks)
    wsweeps = int(sum(c["sweeps"] for c in win))
    v = Verdict(passed=False, reasons=[], settled_chunk=k, settled_sweep=int(blocks[k]["t0"]), window_sweeps=wsweeps,
                n_tau=wsweeps / tau_ref, tau_alpha=tau_ref, tau_last=float(taus[-1]),
                tau_earlier=float(np.exp(np.mean(np.log(taus[:-1])))), trend=tr, rule=rule.params())
    v.tau_ratio = v.tau_last / v.tau_earlier
    v.z = float(z_of(hist.sum(0), cnt.sum()))
    if tr is not None:
        v.z_err = tr.mean_err
    zc = chunk_z[k:]
    scatter = float(np.std(zc, ddof=1) / math.sqrt(len(zc))) if len(zc) > 1 and np.all(np.isfinite(zc)) else math.nan
    v.z_chunks_err = float(np.nanmax([v.z_err, scatter]))
    if tr is None:
        v.reasons.append(f"too few pressure blocks since sweep {v.settled_sweep} for the Z trend test "
                         f"(< min_blocks = {rule.min_blocks})")
    elif tr.coarsest_block_sweeps < rule.block_tau * tau_ref:
        v.reasons.append(f"window since sweep {v.settled_sweep} too short for the Z trend test: its coarsest "
                         f"blocks last {tr.coarsest_block_sweeps / tau_ref:.2f} tau_alpha < block_tau = "
                         f"{rule.block_tau:g} (min_blocks = {rule.min_blocks})")
    elif not tr.ok:
        v.reasons.append(f"Z trend since sweep {v.settled_sweep}: slope {tr.slope * tau_ref:+.3g} +- "
                         f"{tr.err * tau_ref:.2g} per tau_alpha, t = {tr.t:+.2f} beyond {tr.threshold:.2f} "
                         f"({tr.dof} dof, trend_sigma = {rule.trend_sigma:g}): still aging")
    return v


def judge(chunks: list, blocks: list, rule: SettledRule, min_tau: float, z_of: Callable) -> Verdict:
    """Judge a chain by the ``settled-v2`` rule, or ``settled-eos-v1`` for an `EOSRule` (module docstring).

    chunks : per chunk a dict with ``tau_alpha`` (nan if F_s stayed above 1/e) and ``sweeps``
        (production); blocks : per chunk `chunk_blocks` output plus ``t0`` (chain sweep at which
        its production starts); z_of(hist, n_configs) : Z from a summed gap histogram.
    Windows chunks[k:] with >= min_chunks chunks are tried from the earliest k; the first that
    passes every condition is the settled window. Refused: the reasons of the earliest window
    whose Z shows no trend, or, if none, of the last min_chunks chunks.
    """
    K = len(chunks)
    if K < rule.min_chunks:
        return Verdict(passed=False, reasons=[f"{K} chunk(s): the rule needs >= min_chunks = {rule.min_chunks} "
                                              "with tau_alpha measured in each"], rule=rule.params())
    first_flat, last = None, None
    chunk_z = np.array([z_of(b["hist"].sum(0), b["counts"].sum()) for b in blocks], float)
    for k in range(K - rule.min_chunks + 1):
        v = _window(k, chunks, blocks, rule, min_tau, z_of, chunk_z)
        if v is None:
            continue
        last = v
        if v.reasons:  # the Z test failed or could not be made
            continue
        if v.n_tau < min_tau:
            v.reasons.append(f"{v.n_tau:.2f} tau_alpha since Z settled at sweep {v.settled_sweep} < min_tau = "
                             f"{min_tau:g} (tau_alpha = {v.tau_alpha:.4g})")
        if isinstance(rule, EOSRule):
            e = math.hypot(v.z_chunks_err, rule.z_eq_err)
            v.z_eos_sigma = (v.z - rule.z_eq) / e if e > 0 else (0.0 if v.z == rule.z_eq else math.inf)
            if not abs(v.z_eos_sigma) <= rule.eos_sigma:
                v.reasons.append(f"Z of the window since sweep {v.settled_sweep} = {v.z:.3f} +- {v.z_chunks_err:.2g} is "
                                 f"{v.z_eos_sigma:+.2f} combined sigma from the bracketed equilibrium z_eq = "
                                 f"{rule.z_eq:.3f} +- {rule.z_eq_err:.2g} (allowed {rule.eos_sigma:g}): "
                                 + ("still aging" if v.z > rule.z_eq else "below equilibrium (from above, or ordering?)"))
        if not (1.0 / rule.tau_factor <= v.tau_ratio <= rule.tau_factor):
            v.reasons.append(f"tau_alpha of the last chunk {v.tau_last:.4g} vs {v.tau_earlier:.4g} before it in the "
                             f"window (x{v.tau_ratio:.2f}, allowed x{rule.tau_factor:g} either way): "
                             + ("still growing (aging)" if v.tau_ratio > 1 else "not consistent"))
        if not v.reasons:
            v.passed = True
            return v
        if first_flat is None:
            first_flat = v
    if first_flat is not None:
        return first_flat
    if last is None:
        nan = [i for i in range(K - rule.min_chunks, K) if not math.isfinite(chunks[i]["tau_alpha"])]
        return Verdict(passed=False, reasons=[f"no window of >= {rule.min_chunks} chunks with tau_alpha measured in "
                                              f"each (F_s stayed above 1/e in chunk(s) {nan})"], rule=rule.params())
    last.settled_chunk = last.settled_sweep = None  # (Z has not settled in any window)
    return last
