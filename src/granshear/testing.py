"""Kill points for the exact-resume tests: a child process arms one, runs a stage, and is
SIGKILLed there (no cleanup, no atexit: what a machine's end or an OOM kill leaves behind).

    from granshear.testing import kill_after_call, kill_in_transaction
    kill_in_transaction(3)                        # inside the 3rd store transaction, before its rename
    kill_after_call(granshear.quench, "relax_min", 20)  # right after the 20th call returns
"""
from __future__ import annotations

import os
import signal

__all__ = ["die", "kill_in_transaction", "kill_after_call"]


def die():
    """SIGKILL this process now."""
    os.kill(os.getpid(), signal.SIGKILL)


def kill_in_transaction(k: int):
    """Die inside the ``k``-th store transaction, when its copy is written but not yet renamed
    over the store (`granshear.storefile`: the rename is the commit)."""
    real, count = os.replace, [0]

    def replace(a, b):
        count[0] += 1
        if count[0] == k:
            die()
        return real(a, b)

    os.replace = replace


def kill_after_call(module, name: str, k: int):
    """Die right after the ``k``-th call of ``module.name`` returns (before its caller uses it)."""
    orig, count = getattr(module, name), [0]

    def wrapped(*a, **kw):
        r = orig(*a, **kw)
        count[0] += 1
        if count[0] == k:
            die()
        return r

    setattr(module, name, wrapped)
