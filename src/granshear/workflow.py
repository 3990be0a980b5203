"""Shared plumbing of the workflow scenes (``workflows/*.py``): presets, parameters from a TOML
file or the command line (stored with the results), cost estimates printed before a run, the
ensemble engine options, and a markdown report that embeds the figures with their numbers.

A scene script does::

    ap = scene_parser(__doc__, PRESETS)
    params, args = resolve_params(ap, PRESETS, argv)
    out = prepare_out(args.out, params)
    ...
    write_report(out, "Fig. 3", params, sections)
"""
from __future__ import annotations

import argparse
import json
import sys
import time
import tomllib
from pathlib import Path

from .provenance import provenance, to_jsonable

__all__ = ["scene_parser", "resolve_params", "prepare_out", "write_report", "format_cost"]


def scene_parser(doc: str, presets: dict, default_out: str) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", choices=sorted(presets), default="small", help="parameter set (default: small)")
    ap.add_argument("--config", help="TOML file with parameters (override the preset)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override one parameter (repeatable); VALUE is parsed as TOML (e.g. n=500, phi_g=[0.6,0.62])")
    ap.add_argument("--out", default=default_out, help=f"output folder (default {default_out})")
    ap.add_argument("--workers", type=int, default=None, help="Dask LocalCluster workers (default: all cores)")
    ap.add_argument("--scheduler", default=None, help="address of a running Dask scheduler (tcp://host:8786)")
    ap.add_argument("--serial", action="store_true", help="run samples in this process (no Dask)")
    ap.add_argument("--estimate-only", action="store_true", help="print the cost estimate and exit")
    return ap


def resolve_params(ap: argparse.ArgumentParser, presets: dict, argv=None):
    """preset < TOML file < --set KEY=VALUE. Unknown keys are errors naming the key."""
    args = ap.parse_args(argv)
    params = dict(presets[args.preset])
    if args.config:
        with open(args.config, "rb") as fh:
            cfg = tomllib.load(fh)
        params.update(_checked(cfg, params, f"{args.config}"))
    for item in args.set:
        if "=" not in item:
            ap.error(f"--set expects KEY=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        try:
            val = tomllib.loads(f"x = {v}")["x"]
        except tomllib.TOMLDecodeError:
            val = v
        params.update(_checked({k.strip(): val}, params, "--set"))
    params["preset"] = args.preset
    return params, args


def _checked(new: dict, known: dict, where: str) -> dict:
    bad = [k for k in new if k not in known]
    if bad:
        raise SystemExit(f"error: unknown parameter(s) {bad} in {where}; known: {sorted(known)}")
    return new


def prepare_out(out, params: dict, count_keys=("samples",)) -> Path:
    """Create the output folder and store params.json (with provenance); a re-run with other
    parameters into the same folder is refused (finished samples would not match), except for
    ``count_keys`` (how many samples: changing them adds or leaves out whole samples, each of
    which is made with the same per-sample parameters); params.json then records the new value."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    pf = out / "params.json"
    clean = to_jsonable(params)
    if pf.exists():
        stored = json.loads(pf.read_text())
        old = stored.get("params", {})
        diff = {k: (old.get(k), v) for k, v in clean.items() if old.get(k) != v and k != "preset"}
        hard = {k: v for k, v in diff.items() if k not in count_keys}
        if hard:
            raise SystemExit(f"error: {out} holds results made with other parameters {hard}; "
                             "use another --out (finished samples are reused only for identical parameters)")
        if diff:
            stored["params"] = {**old, **{k: clean[k] for k in diff}}
            stored.setdefault("count_changes", []).append({k: list(v) for k, v in diff.items()})
            tmp = pf.with_suffix(".json.tmp")
            tmp.write_text(json.dumps(stored, indent=1))
            tmp.replace(pf)
    else:
        pf.write_text(json.dumps(dict(params=clean, provenance=provenance(params=clean)), indent=1))
    return out


def format_cost(core_seconds: float, n_samples: int, workers: int) -> str:
    wall = core_seconds / max(workers, 1)
    return (f"estimated cost: {core_seconds / 3600:.2g} core-hours for {n_samples} samples "
            f"(~{wall / 60:.0f} min wall on {workers} worker(s))")


def write_report(out: Path, title: str, params: dict, sections: list) -> Path:
    """report.md: title, parameters, then sections of (heading, text, [png names], table rows)."""
    lines = [f"# {title}", "", f"Generated {time.strftime('%Y-%m-%d %H:%M')} by `{Path(sys.argv[0]).name}`.", "",
             "## Parameters", "", "```json", json.dumps(to_jsonable(params), indent=1), "```", ""]
    for sec in sections:
        heading, text = sec[0], sec[1]
        figs = sec[2] if len(sec) > 2 else []
        table = sec[3] if len(sec) > 3 else None
        lines += [f"## {heading}", "", text, ""]
        for f in figs:
            lines += [f"![{Path(f).stem}]({Path(f).name})", ""]
        if table:
            cols = list(table[0])
            lines += ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
            for row in table:
                lines.append("| " + " | ".join(_fmt(row[c]) for c in cols) + " |")
            lines.append("")
    path = Path(out) / "report.md"
    path.write_text("\n".join(lines))
    return path


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)
