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
import math
import sys
import time
import tomllib
from pathlib import Path

from .pipeline import BUDGET_KEYS, OPTIONAL_NONE
from .provenance import provenance, to_jsonable
from .validate import DPHI_MAX, E_JAM_MAX, MAX_PARTICLES

__all__ = ["scene_parser", "resolve_params", "prepare_out", "write_report", "format_cost"]


def scene_parser(doc: str, presets: dict, default_out: str) -> argparse.ArgumentParser:
    from .validate import arg_int

    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", choices=sorted(presets), default="small", help="parameter set (default: small)")
    ap.add_argument("--config", help="TOML file with parameters (override the preset)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override one parameter (repeatable); VALUE is parsed as TOML (e.g. n=500, phi_g=[0.6,0.62]); "
                         "none turns an optional one off (min_tau=none: fixed sweeps)")
    ap.add_argument("--out", default=default_out, help=f"output folder (default {default_out})")
    ap.add_argument("--workers", type=arg_int(1), default=None, help="Dask LocalCluster workers (default: all cores)")
    ap.add_argument("--scheduler", default=None, help="address of a running Dask scheduler (tcp://host:8786)")
    ap.add_argument("--serial", action="store_true", help="run samples in this process (no Dask)")
    ap.add_argument("--estimate-only", action="store_true", help="print the cost estimate and exit")
    return ap


def resolve_params(ap: argparse.ArgumentParser, presets: dict, argv=None):
    """preset < TOML file < --set KEY=VALUE. Unknown keys, values of the wrong type (as the
    preset's) or out of range (`RULES`) are errors naming the key (SystemExit, no traceback),
    raised before anything is written."""
    args = ap.parse_args(argv)
    params = dict(presets[args.preset])
    if args.config:
        try:
            with open(args.config, "rb") as fh:
                cfg = tomllib.load(fh)
        except FileNotFoundError:
            raise SystemExit(f"error: --config {args.config}: no such file") from None
        except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise SystemExit(f"error: --config {args.config} is not a readable TOML file: {exc}") from None
        params.update(_checked(cfg, params, f"{args.config}"))
    for item in args.set:
        if "=" not in item:
            ap.error(f"--set expects KEY=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        try:
            val = tomllib.loads(f"x = {v}")["x"]
        except tomllib.TOMLDecodeError:
            val = v
        if k.strip() in OPTIONAL_NONE and v.strip().lower() in ("none", "null"):
            val = None  # (TOML has no null: `--set min_tau=none` turns that option off)
        params.update(_checked({k.strip(): val}, params, "--set"))
    check_together(params)
    params["preset"] = args.preset
    return params, args


def check_together(p: dict) -> dict:
    """Rules between a scene's parameters, checked with the others before any work (SystemExit
    naming them): every AQS step below max_strain and at most `MAX_STEPS` steps of it, dphi_min
    below dphi0, each phi_g one that swap MC can equilibrate in d dimensions (`PHI_MAX`)."""
    from .validate import MAX_STEPS

    def values(k):
        v = p.get(k)
        return [] if v is None else list(v) if isinstance(v, (list, tuple)) else [v]

    for key in ("max_strain", "strain_max"):
        for step in values("step") if values(key) else ():
            top = max(values(key))
            if step > top:
                raise SystemExit(f"error: parameter step ({step:g}) must not exceed {key} ({top:g}): choose a smaller "
                                 f"step (the paper's is 1e-4)")
            if top / step > MAX_STEPS:
                raise SystemExit(f"error: parameter step ({step:g}) makes {top / step:.3g} strain steps to {key} = "
                                 f"{top:g} (at most {MAX_STEPS:.0e}): choose a larger step")
    if p.get("dphi_min") is not None and p.get("dphi0") is not None and not p["dphi_min"] < p["dphi0"]:
        raise SystemExit(f"error: parameter dphi_min ({p['dphi_min']:g}) must be smaller than dphi0 ({p['dphi0']:g}) "
                         "(the quench halves dphi from dphi0 down to dphi_min)")
    if values("phi_g") and p.get("d") in (2, 3):
        from .swapmc.grow import PHI_MAX

        top = PHI_MAX[p["d"]]
        bad = [x for x in values("phi_g") if x > top]
        if bad:
            raise SystemExit(f"error: parameter phi_g ({bad[0]:g}) is above what swap MC can equilibrate for this "
                             f"model in {p['d']}D (phi_g <= {top:g}); the glass/jamming region lies beyond")
    return p


def _num(lo=None, hi=None, lo_open=True, hi_open=True, integer=False, choices=None):
    def check(v):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and not isinstance(v, int)):
            return False
        if not math.isfinite(v) or (choices is not None and v not in choices):
            return False
        if lo is not None and (v <= lo if lo_open else v < lo):
            return False
        return not (hi is not None and (v >= hi if hi_open else v > hi))

    rng = (f"one of {list(choices)}" if choices else
           (("an integer" if integer else "a finite number") +
            (f" {'>' if lo_open else '>='} {lo}" if lo is not None else "") +
            (f" and {'<' if hi_open else '<='} {hi}" if hi is not None else "")))
    return check, rng


_POS, _FRAC, _COUNT = _num(0), _num(0, 1), _num(1, lo_open=False, integer=True)
_DPHI = _num(0, DPHI_MAX)


def _minimizer_names():
    from .minimizers import MINIMIZERS

    return set(MINIMIZERS)
#: allowed values of the scenes' parameters by name (a list value: each element)
RULES = dict(
    n=_num(2, MAX_PARTICLES, lo_open=False, hi_open=False, integer=True), d=_num(choices=(2, 3), integer=True), samples=_COUNT, sweeps=_COUNT,
    seed=_num(0, lo_open=False, integer=True), max_cycles=_COUNT, bins=_COUNT, n_fit_min=_COUNT, ns=_COUNT,
    phi_g=_num(0, 1, lo_open=False), phi_start=_FRAC, phi0=_FRAC, phi_mct=_FRAC, phi_r=_FRAC, x=_FRAC,
    c=_FRAC, p0=_POS, max_strain=_POS, step=_POS, strain_max=_POS, anneal_step=_POS, snap_every=_POS,
    eps_min=_POS, tol=_FRAC, dphi0=_DPHI, dphi_min=_DPHI, dphi_p=_DPHI, e_jam=_num(0, E_JAM_MAX, hi_open=False),
    dec_steps=_POS, swap_window=_POS, poisson=_num(-1, 1), eps_r=_POS, strains=_num(0, lo_open=False), max_step=_num(0, lo_open=False),
    min_tau=_num(0, lo_open=False), aqs_maxiter=_COUNT, quench_maxiter=_COUNT, checkpoint_every=_COUNT,
    quench_checkpoint_every=_COUNT,
    aqs_minimizer=(lambda v: v is None or v in _minimizer_names(), "None or a name of granshear.minimizers.MINIMIZERS"),
    n_boot=_num(10, lo_open=False, integer=True), boot_seed=_num(0, lo_open=False, integer=True),
    phi_r_measured=_FRAC,
)


#: parameters that take one value or one value per item (`per_item`): swap-MC sweeps per
#: phi_g, the AQS step and the AQS minimiser per P0
PER_ITEM_KEYS = ("sweeps", "step", "aqs_minimizer")


def _checked(new: dict, known: dict, where: str) -> dict:
    bad = [k for k in new if k not in known]
    if bad:
        raise SystemExit(f"error: unknown parameter(s) {bad} in {where}; known: {sorted(known)}")
    for k, v in new.items():
        ref = known[k]
        if v is None and k in OPTIONAL_NONE:  # (None: that option off, e.g. min_tau: fixed sweeps)
            continue
        if k in PER_ITEM_KEYS:  # one value for every item or a list (its length: `per_item`)
            ref = ref[0] if isinstance(ref, (list, tuple)) and ref else ref
            if isinstance(v, (list, tuple)):
                ref = [ref]
        number = isinstance(ref, (int, float)) and not isinstance(ref, bool)
        if isinstance(ref, (list, tuple)) != isinstance(v, (list, tuple)) or (
                isinstance(ref, str) and not isinstance(v, str)) or (
                number and (isinstance(v, bool) or not isinstance(v, (int, float)))) or (
                isinstance(ref, int) and number and not isinstance(v, int)):
            want = "a list" if isinstance(ref, (list, tuple)) else type(ref).__name__
            raise SystemExit(f"error: parameter {k} in {where} must be {want} like the preset's {ref!r}, got {v!r}")
        if k in RULES:
            ok, rng = RULES[k]
            vals = v if isinstance(v, (list, tuple)) else [v]
            if isinstance(v, (list, tuple)) and not v:
                raise SystemExit(f"error: parameter {k} in {where} must not be an empty list")
            for x in vals:
                if not ok(x):
                    raise SystemExit(f"error: parameter {k} in {where} must be {rng}"
                                     f"{' (each element)' if isinstance(v, (list, tuple)) else ''}, got {v!r}")
    return new


#: scene parameters that bound the effort, never the result (the sample tasks' keys of the same
#: names): a run folder may be resumed with other values (params.json records each change)
BUDGET_PARAMS = BUDGET_KEYS
#: scene parameters that add samples beside the others when they grow (fig3's ``groups``): a run
#: folder may be continued with a value that extends the stored one (`extends`), so that its
#: stored samples stay tasks of the run, unchanged (params.json records each, ``extensions``)
EXTEND_PARAMS = ("groups",)


def _fixed(v):
    """An entry of an `EXTEND_PARAMS` list without its `BUDGET_PARAMS` (what identifies it)."""
    return {k: x for k, x in v.items() if k not in BUDGET_PARAMS} if isinstance(v, dict) else v


def extends(old, new, unused=None) -> bool:
    """True if parameter value ``new`` extends ``old``: both lists (``old`` None or absent: an
    empty one) and ``old`` is the start of ``new`` (entries only added at the end; an entry that
    is a table may differ from its old self in `BUDGET_PARAMS` only, e.g. a group's max_sweeps,
    or in anything where ``unused(i, old_entry, new_entry)`` says that nothing stored of old entry i
    would be reused by the new one: e.g. a group none of whose samples exists yet)."""
    old = [] if old is None else old
    return (isinstance(old, list) and isinstance(new, list) and len(new) >= len(old)
            and all(_fixed(a) == _fixed(b) or (unused is not None and unused(i, a, b))
                    for i, (a, b) in enumerate(zip(old, new))))


def changed_entries(old, new) -> list:
    """Indices of the entries of list ``old`` that ``new`` redefines beyond `BUDGET_PARAMS`."""
    return [i for i, (a, b) in enumerate(zip(old or [], new)) if _fixed(a) != _fixed(b)]


def prepare_out(out, params: dict, count_keys=("samples",), unused=None, analysis_keys=()) -> Path:
    """Create the output folder and store params.json (with provenance); a re-run with other
    parameters into the same folder is refused (finished samples would not match), except for
    ``count_keys`` (how many samples: changing them adds or leaves out whole samples, each of
    which is made with the same per-sample parameters), `BUDGET_PARAMS` (a minimiser's
    iteration budget) and `EXTEND_PARAMS` grown by entries at the end (`extends`: e.g. a `central`
    run folder continued as `deep`, which adds sample groups; with ``unused(key, i, old, new)``,
    the scene's word that nothing stored in ``out`` for entry i of ``key`` would be reused by its
    new definition, such an entry may also be redefined) and ``analysis_keys`` (the scene's parameters
    that only its analysis reads, never a stored run: e.g. fig4's cluster sizes); params.json then
    records the new value (``count_changes``, ``budget_changes``, ``extensions``, the latter with the
    indices it redefined, ``analysis_changes``)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise SystemExit(f"error: --out {out} exists and is not a folder; choose another --out")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SystemExit(f"error: --out {out}: cannot create the output folder ({exc})") from None
    pf = out / "params.json"
    clean = to_jsonable(params)
    # NOTE: params.json of a folder without any result (a command that failed before its first
    # sample) binds nothing: it is replaced rather than refusing the corrected command
    if pf.exists() and not any(q.is_file() and q.name != "params.json" and not q.name.endswith(".lock")
                               and ".tmp" not in q.name
                               for q in out.rglob("*")):
        pf.unlink()
    if pf.exists():
        from .validate import read_json_file

        try:
            stored = read_json_file(pf, "params.json of a scene's run folder")
        except ValueError as exc:
            raise SystemExit(f"error: {exc}") from None
        if not isinstance(stored, dict):
            raise SystemExit(f"error: {pf} is not a params.json of a scene's run folder (not a JSON object)")
        old = stored.get("params", {})
        diff = {k: (old.get(k), v) for k, v in clean.items() if old.get(k) != v and k != "preset"}
        grown = tuple(k for k, v in diff.items() if k in EXTEND_PARAMS
                      and extends(*v, unused=None if unused is None else (lambda i, a, b, k=k: unused(k, i, a, b))))
        hard = {k: v for k, v in diff.items() if k not in tuple(count_keys) + BUDGET_PARAMS + grown
                + tuple(analysis_keys)}
        if hard:
            raise SystemExit(f"error: {out} holds results made with other parameters {hard}; "
                             "use another --out (finished samples are reused only for identical parameters)")
        if diff:
            stored["params"] = {**old, **{k: clean[k] for k in diff}}
            now = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
            for name, keys in (("count_changes", tuple(count_keys)), ("budget_changes", BUDGET_PARAMS),
                               ("extensions", grown), ("analysis_changes", tuple(analysis_keys))):
                change = {k: list(v) for k, v in diff.items() if k in keys}
                if change:
                    # (each entry: {key: [old, new], ..., "time": when the resume asked for it};
                    # an extension also names the preset that asked for it)
                    extra = dict(preset=clean.get("preset")) if name == "extensions" else {}
                    if name == "extensions":
                        redefined = {k: changed_entries(*diff[k]) for k in grown}
                        extra["redefined"] = {k: v for k, v in redefined.items() if v}
                    stored.setdefault(name, []).append(dict(change, time=now, **extra))
            tmp = pf.with_suffix(".json.tmp")
            tmp.write_text(json.dumps(stored, indent=1))
            tmp.replace(pf)
    else:
        pf.write_text(json.dumps(dict(params=clean, provenance=provenance(params=clean)), indent=1))
    return out


def _duration(seconds: float) -> str:
    """A wall time in the unit a person plans with: minutes up to 2 h, hours up to 2 days, days."""
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    if seconds < 172800:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86400:.0f} days"


#: cluster sizes the estimate of a run too long for one machine is also given for
CLUSTER_WORKERS = (100, 1000)


def format_cost(core_seconds: float, n_samples: int, workers: int) -> str:
    """The printed estimate: core-hours, the wall time on ``workers`` (and, for a run of more than
    two days there, on `CLUSTER_WORKERS` workers too: a sample is one task, so with samples of
    the mean length the wall time is ceil(samples / workers) samples long)."""
    wall = core_seconds / max(workers, 1)
    more = ""
    if wall > 172800 and n_samples > workers:
        per = core_seconds / max(n_samples, 1)
        more = "; " + ", ".join(f"~{_duration(math.ceil(n_samples / w) * per)} on {w} workers"
                                for w in CLUSTER_WORKERS if w > workers)
    return (f"estimated cost: {core_seconds / 3600:.2g} core-hours for {n_samples} samples "
            f"(~{_duration(wall)} wall on {workers} worker(s){more}; measured on a loaded 2-core machine, "
            "pipeline.estimate_sample_seconds: small N runs up to ~2x faster on free cores)")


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


def per_item(p: dict, key: str, over: str) -> dict:
    """``p[key]`` per element of the list ``p[over]``: one number for all of them or a list with
    one value each (e.g. swap-MC ``sweeps`` per ``phi_g``, the AQS ``step`` per ``p0``); a list
    of another length is an error naming both."""
    v = p[key]
    if isinstance(v, (list, tuple)):
        if len(v) != len(p[over]):
            raise SystemExit(f"error: {key} ({list(v)}) needs one value per {over} ({list(p[over])}), or one number")
        return dict(zip(p[over], v))
    return {x: v for x in p[over]}


def sweeps_per_phi_g(p: dict) -> dict:
    """Swap-MC production sweeps per phi_g of a scene's parameters: ``sweeps`` is one number for
    every phi_g or a list with one value per phi_g (deeper states relax more slowly: tau_alpha
    grows ~4x per 0.01 of phi_g above 0.60, docs/swapmc.md); a list of another length is an error."""
    return per_item(p, "sweeps", "phi_g")


def run_scene(main, argv=None) -> int:
    """Run a scene's ``main`` as a command: errors about stored data (`StoreError`: a run of other
    parameters, a store locked by another process, a corrupt file; `ResumeMismatchError`: a
    resume that does not recompute the stored rows) and LAMMPS being absent are printed as one
    ``error: ...`` line on stderr with exit status 2, not as a traceback (nothing stored is
    touched by the message), and so are a minimisation that did not converge, files (missing,
    a full disk) and memory; Ctrl-C prints "interrupted: resume with the same command" (exit
    130: every sample checkpoints). Other exceptions are bugs and keep their traceback; with
    GRANSHEAR_DEBUG=1 every error does."""
    from .lammps_runtime import LammpsNotAvailable, NotConvergedError
    from .shear.checkpoints import ResumeMismatchError
    from .storelock import StoreError
    from .validate import INTERRUPTED, INTERRUPTED_STATUS, debugging, error_line

    try:
        return main(argv) if argv is not None else main()
    except KeyboardInterrupt:
        if debugging():
            raise
        print(INTERRUPTED, file=sys.stderr)
        return INTERRUPTED_STATUS
    except (StoreError, ResumeMismatchError, LammpsNotAvailable, NotConvergedError, OSError, MemoryError) as exc:
        if debugging():
            raise
        print(f"error: {error_line(exc, name_class=True)}", file=sys.stderr)
        return 2
