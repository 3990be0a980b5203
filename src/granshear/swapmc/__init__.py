"""Hard-sphere / hard-disk swap Monte Carlo (paper, Methods "Swap algorithm").

`equilibrate(n, d, phi, sweeps, seed=0, swap_fraction=0.2)` grows an overlap-free state at
exactly phi (`grow`), tunes the displacement, runs a production chain (detailed balance) and
returns a `SwapMCResult` with the final `packing`, the compressibility factor Z = beta P / rho
with its error bar, acceptances per move kind and the MSD / F_s(k, t) / tau_alpha diagnostics.
`equilibrate_until` chains such runs until the production covers min_tau tau_alpha (F_s) and
`sample_chain` draws samples spaced by tau_alpha from one chain (`chain.py`); when a chain counts
as equilibrated is its rule (`rule.py`: 'legacy', 'settled-v2' (`SettledRule`) or 'settled-eos-v1'
(`EOSRule`: settled-v2 and Z agreeing with the equilibrium Z measured by bracketing, `bracket.py`,
tabulated in `eos.py`)).
Time is measured in sweeps (N attempted moves of either kind); lengths in mean diameters.
"""
from .chain import (ChainResult, ChainSamples, assess_stored, equilibrate_until, sample_chain,  # noqa: F401
                    stationarity, stored_rule)
from .rule import EOSRule, SettledRule, Verdict  # noqa: F401
from .bracket import BracketResult, ChainWindow, bracket  # noqa: F401
from .driver import SwapMCResult, equilibrate, tuned_run  # noqa: F401
from .grow import compress, grow  # noqa: F401
from .state import MCState  # noqa: F401

__all__ = ["equilibrate", "SwapMCResult", "grow", "compress", "MCState", "tuned_run", "equilibrate_until", "ChainResult",
           "sample_chain", "ChainSamples", "SettledRule", "EOSRule", "Verdict", "stored_rule", "assess_stored",
           "bracket", "ChainWindow", "BracketResult"]
