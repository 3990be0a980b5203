r"""The equilibrium Z of a swap-MC fluid by bracketing: chains from below and from above agree.

A chain that ages into phi from a less annealed state (grown, or compressed from the rung below)
has Z falling towards equilibrium; one started from a *more* annealed state (a settled state at a
higher phi, expanded) has Z rising towards it. Each side alone can look flat for longer than its
blocks (docs/swapmc.md, "Bracketing": at phi = 0.64, N = 1000, chains from below passed settled-v2
at Z = 33.7-33.9 while one from above sat at 33.1 for 2.4e7 sweeps). Equilibrium is bracketed
between the two sides; when they agree within errors the bracket has closed and their common
value is the equilibrium Z, with an error that also counts half their difference.
The side "from above" bounds Z_eq only if its start is more annealed than equilibrium at phi:
a state that has *settled* at a higher phi (passed its rule there) qualifies (at 0.64 the 0.65
state expanded started at Z = 32.7, below Z_eq, and stayed below it); a state still ageing at the
higher phi may not (expanded, its Z first rises in a fast transient whatever its annealing), so
such a chain is labelled as what it is and its bracket read with care (docs/swapmc.md).

Errors: one chain's window of chunks (each a few tau_alpha) gives the sweeps-weighted mean of the
chunks' Z; its error is the larger of the chunks' quoted errors combined and the batch-means error
std(Z_chunk) / sqrt(chunks), inflated by sqrt((1 + r) / (1 - r)) for the chunks' lag-1
autocorrelation r (bias-corrected, r + (1 + 3 r) / n, Marriott & Pope 1954; clipped to [0, 0.9];
from >= 4 chunks): chunk-to-chunk scatter, not the blocks inside a chunk, is what a slow Z shows.
Coverage of the 2-sigma interval, measured on AR(1) chunk series (tests/test_swapmc_bracket.py):
0.94 / 0.90 / 0.82 for lag-1 correlation 0 / 0.3 / 0.6 with 12 chunks (0.92 / 0.86 / 0.74 with
6): few strongly correlated chunks cannot give a reliable error, so chunks should last several
tau_alpha and the bracket (two sides that must agree) is the safeguard; r is reported.

Several chains: each side's Z is the inverse-variance mean of its chains, the errors those of a
random-effects combination: the excess variance of the chains' means over their own errors
*within* each side (DerSimonian & Laird, Control. Clin. Trials 7, 177 (1986), pooled over the
sides: tau^2 = max(0, (Q - df) / sum_sides (S1 - S2 / S1)), Q the weighted squared deviations
from each side's mean, df = chains - sides, S1, S2 the sums of a side's weights and of their
squares) is added to every window's error squared. Within a side only: the difference between
the sides is what is tested and must not widen its own error; with one chain per side tau^2 = 0. At phi =
0.64 (N = 1000) the chains' means scatter by ~0.25 against errors of 0.07-0.13 from inside each
chain: Z is correlated beyond even a chain's blocking (its blocking error has not reached a
plateau at 10 blocks of 2e6 sweeps), and the scatter between chains is what measures that.

    from granshear.swapmc.bracket import ChainWindow, bracket
    b = bracket([ChainWindow.from_store("below.h5", "chain0", "below"),
                 ChainWindow.from_store("above.h5", "chain0", "above")], sigma=2.0)
    b.passed, b.z, b.z_err, b.sigma, b.message
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

__all__ = ["ChainWindow", "BracketResult", "bracket", "window_mean", "excess_variance"]

SIDES = ("below", "above")


def window_mean(z, z_err, sweeps) -> tuple:
    """(mean, error, lag-1 autocorrelation) of a chain window's chunk Z (module docstring)."""
    z, e, w = (np.asarray(a, float) for a in (z, z_err, sweeps))
    n = len(z)
    if n == 0 or not (len(e) == n == len(w)):
        raise ValueError(f"z, z_err and sweeps must be non-empty and of one length, got {len(z)}, {len(e)}, {len(w)}")
    if not (np.all(np.isfinite(z)) and np.all(np.isfinite(e)) and np.all(e >= 0) and np.all(w > 0)):
        raise ValueError("chunk Z and errors must be finite (errors >= 0) and chunk sweeps > 0")
    w = w / w.sum()
    mean = float(w @ z)
    quoted = float(math.sqrt(np.sum((w * e) ** 2)))
    if n < 2:
        return mean, quoted, float("nan")
    r = float("nan")
    inflate = 1.0
    if n >= 4:
        d = z - z.mean()
        r = float((d[:-1] @ d[1:]) / (d @ d)) if d @ d > 0 else 0.0
        r = float(np.clip(r + (1 + 3 * r) / n, 0.0, 0.9))
        inflate = math.sqrt((1 + r) / (1 - r))
    batch = float(np.std(z, ddof=1) / math.sqrt(n)) * inflate
    return mean, max(quoted, batch), r


@dataclass(frozen=True)
class ChainWindow:
    """One chain's stationary window: its chunks' Z, their quoted errors and production sweeps,
    the side from which the chain approached phi ('below': Z falling; 'above': Z rising), a label."""

    z: tuple
    z_err: tuple
    sweeps: tuple
    side: str
    label: str = ""

    def __post_init__(self):
        if self.side not in SIDES:
            raise ValueError(f"side must be one of {SIDES} (how the chain approached phi), got {self.side!r}")
        object.__setattr__(self, "_stats", window_mean(self.z, self.z_err, self.sweeps))  # (validates, once)

    @property
    def chunks(self) -> int:
        return len(self.z)

    def mean(self) -> tuple:
        """(Z, error) of the window (`window_mean`)."""
        return self._stats[:2]

    @property
    def lag1(self) -> float:
        """The chunks' bias-corrected lag-1 autocorrelation of Z (nan below 4 chunks)."""
        return self._stats[2]

    @classmethod
    def from_chunks(cls, chunks: Sequence[dict], side: str, label: str = "", first: int = 0):
        """From chunk dicts with ``z`` (or ``compressibility``), ``z_err`` (or
        ``compressibility_error``) and ``sweeps``, from chunk ``first`` on."""
        rows = list(chunks)[first:]
        if not rows:
            raise ValueError(f"no chunks from chunk {first} on (the chain has {len(list(chunks))})")
        z = tuple(float(c["z"] if "z" in c else c["compressibility"]) for c in rows)
        e = tuple(float(c["z_err"] if "z_err" in c else c["compressibility_error"]) for c in rows)
        return cls(z, e, tuple(float(c["sweeps"]) for c in rows), side, label)

    @classmethod
    def from_store(cls, path, run_name: str, side: str, first: Optional[int] = None, label: Optional[str] = None):
        """The window of the chain ``run_name`` stored in ``path`` (read only): its finished chunks
        from ``first`` on; by default from the settled chunk of its verdict (a chain refused by its
        rule, or without a verdict, needs ``first``)."""
        from ..store import Store

        from .chain import finished_chunks

        st = Store(path, create=False)
        a = st.run_attrs(run_name)
        if a.get("kind") != "swapmc_chain":
            raise ValueError(f"{path}: '{run_name}' is not a swap-MC chain record (kind {a.get('kind')!r})")
        rows = [st.run_attrs(name)["result"] for name in finished_chunks(st, run_name)]
        if first is None:
            v = (a.get("result") or {}).get("verdict") or {}
            if v.get("passed") and v.get("settled_chunk") is not None:
                first = int(v["settled_chunk"])
            else:
                raise ValueError(f"{path}: chain '{run_name}' did not pass its rule (or has no verdict): say from which "
                                 f"chunk its window starts (first = 0..{len(rows) - 1})")
        return cls.from_chunks(rows, side, f"{path}:{run_name}" if label is None else label, first)


@dataclass
class BracketResult:
    """Whether chains from below and from above agree on Z (module docstring).

    passed : both sides present, each chain with >= min_chunks chunks, |sigma| <= threshold
    z, z_err : the bracketed Z (inverse-variance mean of the sides) and its error (the larger of
        the combined error and half the difference of the sides); meaningful when passed
    z_below, z_below_err, z_above, z_above_err : each side's Z and error; chains_* : per side
    sigma : (z_above - z_below) / hypot(errors) (a closed bracket: |sigma| small; an open one from
        aging chains: sigma < 0, the side from below still higher)
    threshold : the allowed |sigma|; reasons : why not passed; windows : (label, side, Z, err, chunks,
        lag-1 correlation of the chunks' Z); between : the between-chain standard deviation sqrt(tau^2)
        (within the sides) added to every window's error (0 with one chain per side)
    """

    passed: bool
    z: float
    z_err: float
    z_below: float
    z_below_err: float
    z_above: float
    z_above_err: float
    sigma: float
    threshold: float
    chains_below: int
    chains_above: int
    reasons: list = field(default_factory=list)
    windows: list = field(default_factory=list)
    between: float = 0.0

    @property
    def message(self) -> str:
        sides = (f"from below {self.z_below:.3f} +- {self.z_below_err:.2g} ({self.chains_below} chain(s)), from above "
                 f"{self.z_above:.3f} +- {self.z_above_err:.2g} ({self.chains_above}); between-chain sd "
                 f"{self.between:.2g}")
        if self.passed:
            return f"bracket closed: Z = {self.z:.3f} +- {self.z_err:.2g} ({sides}: {self.sigma:+.2f} sigma)"
        return "bracket NOT closed: " + "; ".join(self.reasons)

    def scalars(self) -> dict:
        def c(v):
            return None if isinstance(v, float) and not math.isfinite(v) else v

        return dict(passed=self.passed, z=c(self.z), z_err=c(self.z_err), z_below=c(self.z_below),
                    z_below_err=c(self.z_below_err), z_above=c(self.z_above), z_above_err=c(self.z_above_err),
                    sigma=c(self.sigma), threshold=self.threshold, chains_below=self.chains_below,
                    chains_above=self.chains_above, between=self.between, reasons=list(self.reasons),
                    message=self.message,
                    windows=[list(w) for w in self.windows])


def excess_variance(groups) -> float:
    """DerSimonian-Laird between-chain variance tau^2, pooled over ``groups`` (each a pair of
    arrays: means and their errors; deviations from each group's own mean); 0 without a group of
    two or more."""
    q = df = den = 0.0
    for z, e in groups:
        z, e = np.asarray(z, float), np.asarray(e, float)
        if len(z) < 2:
            continue
        w = 1 / e**2
        zm = float(np.sum(w * z) / np.sum(w))
        q += float(np.sum(w * (z - zm) ** 2))
        df += len(z) - 1
        s1, s2 = float(np.sum(w)), float(np.sum(w**2))
        den += s1 - s2 / s1
    return max(0.0, (q - df) / den) if df > 0 else 0.0


def _side(windows, tau2):
    ms = [w.mean() for w in windows]
    z = np.array([m[0] for m in ms])
    e2 = np.array([m[1] for m in ms]) ** 2 + tau2
    zm = float(np.sum(z / e2) / np.sum(1 / e2))
    return zm, float(1 / math.sqrt(np.sum(1 / e2)))


def bracket(windows: Sequence[ChainWindow], sigma: float = 2.0, min_chunks: int = 3,
            max_err: Optional[float] = None) -> BracketResult:
    """Judge whether the chains' windows bracket the equilibrium Z (module docstring): each side's
    Z, their difference in combined errors against ``sigma`` (Gaussian, two-sided), each window with
    >= ``min_chunks`` chunks, and (``max_err``) the bracketed Z's error at most that: sides that
    agree only because the chains of one side scatter widely make a bracket too wide to use."""
    if isinstance(sigma, bool) or not isinstance(sigma, (int, float)) or not (math.isfinite(sigma) and 0 < sigma <= 10):
        raise ValueError(f"sigma (allowed |Z_above - Z_below| in combined errors) must be a number in (0, 10], got {sigma!r}")
    if isinstance(min_chunks, bool) or not isinstance(min_chunks, int) or min_chunks < 2:
        raise ValueError(f"min_chunks (chunks per chain window) must be an integer >= 2, got {min_chunks!r}")
    if max_err is not None and (isinstance(max_err, bool) or not isinstance(max_err, (int, float))
                                or not (math.isfinite(max_err) and max_err > 0)):
        raise ValueError(f"max_err (the largest error of a usable bracketed Z) must be None or a number > 0, got {max_err!r}")
    windows = list(windows)
    if not all(isinstance(w, ChainWindow) for w in windows):
        raise ValueError("windows must be ChainWindow objects (ChainWindow.from_store / from_chunks)")
    reasons = []
    short = [w.label or f"#{i}" for i, w in enumerate(windows) if w.chunks < min_chunks]
    if short:
        reasons.append(f"chain window(s) {short} have fewer than min_chunks = {min_chunks} chunks")
    by = {s: [w for w in windows if w.side == s and w.chunks >= min_chunks] for s in SIDES}
    nan = float("nan")
    used = by["below"] + by["above"]
    if any(w.mean()[1] <= 0 for w in used):
        raise ValueError("a chain window has a zero error: give chunks with their quoted errors")
    tau2 = excess_variance([([w.mean()[0] for w in by[s]], [w.mean()[1] for w in by[s]]) for s in SIDES])
    res = {}
    for s in SIDES:
        if by[s]:
            res[s] = _side(by[s], tau2)
        else:
            res[s] = (nan, nan)
            reasons.append(f"no chain from {s} with >= {min_chunks} chunks (a bracket needs both sides)")
    (zb, eb), (za, ea) = res["below"], res["above"]
    sig, z, zerr = nan, nan, nan
    if by["below"] and by["above"]:
        e = math.hypot(ea, eb)
        sig = (za - zb) / e
        w = np.array([1 / eb**2, 1 / ea**2])
        z = float((w[0] * zb + w[1] * za) / w.sum())
        zerr = max(float(1 / math.sqrt(w.sum())), abs(za - zb) / 2)
        if not abs(sig) <= sigma:
            reasons.append(f"the sides disagree: from above {za:.3f} +- {ea:.2g}, from below {zb:.3f} +- {eb:.2g}, "
                           f"{sig:+.2f} combined sigma (allowed {sigma:g})"
                           + ("; the chains from below are still above: still aging, or Z correlated beyond "
                              "their windows" if sig < 0 else ""))
        elif max_err is not None and zerr > max_err:
            reasons.append(f"the sides agree ({sig:+.2f} sigma) but the bracketed Z = {z:.3f} +- {zerr:.2g} is wider than "
                           f"max_err = {max_err:g} (between-chain sd {math.sqrt(tau2):.2g}): more or longer chains")
    wins = [(w.label, w.side, *w.mean(), w.chunks, w.lag1) for w in windows]
    return BracketResult(passed=not reasons, z=z, z_err=zerr, z_below=zb, z_below_err=eb, z_above=za, z_above_err=ea,
                         sigma=sig, threshold=float(sigma), chains_below=len(by["below"]),
                         chains_above=len(by["above"]), reasons=reasons, windows=wins, between=math.sqrt(tau2))
