"""How far a run folder of a workflow scene has got (``granshear status RUN``): one row per
sample store — its stage, how far its shear got and what its steps cost so far — for runs
longer than a session (the Fig. 3 ensembles), read from the stores only (nothing is written;
a store being written by a running worker is read as last committed).

The remaining time of a shear under way is (max_strain - strain) / step x the mean wall time
of its last ``recent`` steps: near jamming that is a rough figure (an unjammed stretch costs
10-100x a jammed one), said so in the output.
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

__all__ = ["sample_status", "run_status", "format_status"]

#: steps whose mean wall time extrapolates a shear under way
RECENT_STEPS = 20


def sample_status(path, recent: int = RECENT_STEPS) -> dict:
    """The state of one sample store: ``stage`` ("finished", "shear", "quench" (stored),
    "quench/queued" (swap MC done: quenching, as a quench is stored when it ends, or waiting for a
    worker), "swap MC" or "created"), and for a shear its ``strain``, ``max_strain``, ``steps``,
    ``aqs_hours`` (wall so far), ``recent_seconds_per_step``, ``unjammed_now`` (last P < 1e-8) and
    ``remaining_hours``; ``written_minutes_ago`` (the store's last write: a worker that recomputes a
    sample from its last checkpoint writes nothing new for a while)."""
    from .analysis.curves import P_UNJAM
    from .store import Store

    st = Store(path, create=False)
    runs = st.runs()
    # (a store that a live worker recomputes from its last checkpoint shows no new rows for a
    # while: how long ago it was last written says whether anything is still at work on it)
    d = dict(store=Path(path).name, stage="created",
             written_minutes_ago=(time.time() - Path(path).stat().st_mtime) / 60)
    sample = st.run_attrs("sample") if "sample" in runs else {}
    params = sample.get("params", {})
    if any(r.startswith("swapmc") for r in runs):
        d["stage"] = "swap MC"
        if "swapmc" in runs and st.run_attrs("swapmc").get("complete"):
            # (a quench is stored when it ends, and a shared preparation is copied in before the
            # sample's turn: quenching now, or waiting for a worker)
            d["stage"] = "quench/queued"
    if "quench" in runs:
        d["stage"] = "quench"
    if "shear" in runs:
        lg = st.read_log("shear")
        e = np.asarray(lg.get("strain", []), float)
        if e.size:
            w = np.asarray(lg["wall_time"], float)[1:]
            p = np.asarray(lg["pressure"], float)
            d.update(stage="shear", strain=float(e[-1]), steps=int(e.size - 1), aqs_hours=float(w.sum() / 3600))
            if w.size:
                d["recent_seconds_per_step"] = float(np.mean(w[-recent:]))
            d["unjammed_now"] = bool(p[-1] < P_UNJAM)
            ms, step = params.get("max_strain"), params.get("step")
            if ms is not None and step:
                d["max_strain"] = float(ms)
                if w.size:
                    d["remaining_hours"] = max(0.0, (float(ms) - e[-1]) / float(step)) * d["recent_seconds_per_step"] / 3600
    if sample.get("complete"):
        d["stage"] = "finished"
        d["remaining_hours"] = 0.0
    st.close()
    return d


def _planned(params: dict):
    """Samples the scene plans: samples x phi_g x p0 where the parameters say so, else None."""
    try:
        n = int(params["samples"])
        pg = params["phi_g"] if isinstance(params["phi_g"], list) else [params["phi_g"]]
        p0 = params["p0"] if isinstance(params["p0"], list) else [params["p0"]]
        return n * len(pg) * len(p0)
    except (KeyError, TypeError, ValueError):
        return None


def run_status(folder) -> dict:
    """``rows`` (`sample_status` of every store in ``folder``/samples) and a summary: ``planned``
    (from params.json where it says), ``finished``, ``under_way``, ``remaining_hours_under_way``."""
    folder = Path(folder)
    if not (folder / "samples").is_dir():
        raise FileNotFoundError(f"{folder} is not a run folder of a scene (no samples/ in it)")
    params = {}
    if (folder / "params.json").is_file():
        raw = json.loads((folder / "params.json").read_text())
        params = raw.get("params", raw) if isinstance(raw, dict) else {}
    rows = [sample_status(p) for p in sorted((folder / "samples").glob("*.h5"))]
    busy = [r for r in rows if r["stage"] != "finished"]
    return dict(folder=str(folder), rows=rows, planned=_planned(params), finished=len(rows) - len(busy),
                under_way=len(busy),
                remaining_hours_under_way=float(sum(r.get("remaining_hours", 0.0) for r in busy)))


def _ago(r: dict) -> str:
    m = r.get("written_minutes_ago")
    return "-" if m is None else (f"{m:.0f} min" if m < 120 else f"{m / 60:.0f} h") + " ago"


def format_status(s: dict) -> str:
    """The status as printed by ``granshear status``."""
    def f(v, fmt):
        if v is None or (isinstance(v, float) and not math.isfinite(v)):
            return "-".rjust(len(format(0.0, fmt)))
        return format(v, fmt)

    lines = [f"{'store':32s} {'stage':13s} {'strain':>13s} {'AQS h':>6s} {'s/step':>7s} {'left h':>7s} "
             f"{'written':>8s}"]
    for r in s["rows"]:
        strain = "-" if "strain" not in r else f"{r['strain']:.4f}/{f(r.get('max_strain'), '.3g')}"
        flag = " unjammed" if r.get("unjammed_now") and r["stage"] != "finished" else ""
        lines.append(f"{r['store']:32s} {r['stage']:13s} {strain:>13s} {f(r.get('aqs_hours'), '6.2f')} "
                     f"{f(r.get('recent_seconds_per_step'), '7.1f')} {f(r.get('remaining_hours'), '7.2f')} "
                     f"{_ago(r) if r['stage'] != 'finished' else '':>8s}{flag}")
    planned = s["planned"]
    lines.append(f"{s['finished']} finished" + (f" of {planned} planned" if planned else "")
                 + f", {s['under_way']} under way (~{s['remaining_hours_under_way']:.1f} h of shear left at their"
                 f" last {RECENT_STEPS} steps' pace: near jamming a rough figure)"
                 + (f", {planned - len(s['rows'])} not started" if planned and planned > len(s["rows"]) else ""))
    return "\n".join(lines)
