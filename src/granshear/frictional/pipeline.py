"""The store-backed SM S8 chain for one sample, resumable stage by stage:

    random packing -> compression (phi_J) -> cyclic-shear annealing -> decompression to P0 -> AQS

As for the frictionless pipeline (`granshear.pipeline.sample_task`, `granshear.shear.aqs` with
``resume=True``), calling `prepare_and_shear` again on the same store and run skips every
finished stage and continues the AQS from its last stored step.

What is checkpointed: the tangential contact histories live in LAMMPS and are part of the
state, so a checkpoint is the whole LAMMPS state as a binary restart
(`FrictionalSession.checkpoint`: positions, velocities, box and tilt, every contact's stored
tangential displacement), kept in the run's ``arrays/checkpoint_restart`` (bytes) next to the
same state as a `Packing` (``packings/checkpoint``: diameters, strain) and the stage reached
(``arrays/checkpoint_stage``: 1 compressed, 2 annealed, 3 decompressed, 4 shearing). Each
checkpoint is written in the same store transaction as the log rows it belongs to, so the
stored AQS log always ends at the checkpointed step. Checkpoints are taken after the
compression, every ``checkpoint_cycles`` annealing cycles, after the decompression, and every
``checkpoint_every`` AQS steps or ``checkpoint_seconds``. A resumed run gives the uninterrupted
curve to round-off (tests/test_frictional.py: stress within 1e-9 relative).
"""
from __future__ import annotations

import time
from typing import Optional

import numpy as np

from ..provenance import provenance
from .model import FrictionalModel, FrictionalSession, frictional_packing
from .protocols import (LOG_COLUMNS, FrictionalProtocol, _columns, _measure, compress, cyclic_anneal,
                        decompress_to_pressure, iter_strain_path, jamming_fraction)

__all__ = ["prepare_and_shear", "STAGE_CODES"]

STAGE_CODES = {"compressed": 1, "annealed": 2, "decompressed": 3, "shearing": 4}
_ANNEAL_COLUMNS = LOG_COLUMNS + ("cycle",)


class _Checkpoints:
    """The run in the store: creation or resume checks, reading and writing checkpoints."""

    def __init__(self, store, run, params, start, overwrite, resume):
        from ..shear.runner import stored_run as _stored_run

        self.st, attrs, overwrite = _stored_run(store, run, params, start, resume, overwrite, kind="frictional_aqs")
        self.run = run
        self.state = None
        self.complete = False
        st = self.st
        if attrs is not None:
            self.complete = bool(attrs.get("complete"))
            arrays = st.read_arrays(run)
            if "checkpoint_stage" in arrays:
                self.state = dict(stage=int(arrays["checkpoint_stage"]), arrays=arrays,
                                  blob=arrays["checkpoint_restart"].tobytes(),
                                  packing=st.read_run_packing(run, "checkpoint"),
                                  last_step=int(attrs["last_complete_step"]))
        else:
            st.create_run(run, "frictional_aqs", params, overwrite=overwrite, provenance_=provenance(params=params))
            st.append_log(run, {}, snapshots={"initial": start})

    def save(self, s: FrictionalSession, stage: str, rows=None, arrays=None, snapshots=None):
        arr = dict(arrays or {})
        arr["checkpoint_restart"] = np.frombuffer(s.checkpoint(), dtype=np.uint8)
        arr["checkpoint_stage"] = STAGE_CODES[stage]
        snaps = dict(snapshots or {})
        snaps["checkpoint"] = s.packing(stage=f"frictional_checkpoint_{stage}")
        self.st.append_log(self.run, rows or {}, snapshots=snaps, arrays=arr)


def _stage_arrays(name, log):
    return {f"{name}_{k}": np.asarray(v) for k, v in log.items()}


def _from_arrays(arrays, name, columns):
    out = {k: arrays[f"{name}_{k}"] for k in columns if f"{name}_{k}" in arrays}
    return out if out else {k: np.array([]) for k in columns}


def prepare_and_shear(protocol: FrictionalProtocol, seed: int = 0, store=None, run: Optional[str] = None,
                      overwrite: bool = False, resume: bool = True, progress: bool = False, log_path=None,
                      observers=(), checkpoint_every: int = 10, checkpoint_seconds: float = 60.0,
                      checkpoint_cycles: int = 1) -> dict:
    """The whole SM S8 pipeline for one sample: random packing at phi_start -> compression to
    phi_compress (phi_J recorded; mu_f = ``mu_prepare`` if set) -> ``cycles`` shear cycles ->
    decompression to P0 (checked: P within p0_rtol of p0 before shearing) -> AQS along
    `FrictionalProtocol.aqs_strains`.

    With ``store``/``run`` writes a run of kind "frictional_aqs" (log = the AQS curve in
    `LOG_COLUMNS`; arrays = the other stages' logs ``compress_*``, ``anneal_*``,
    ``decompress_*`` and the checkpoint; packings initial/annealed/final/checkpoint; result =
    phi_J, phi0, P0, timings) and resumes it when called again (``resume=True``; parameters and
    start must match; a complete run is returned as stored). ``observers``: callables given
    every `Step` of every stage (a resumed run calls them only for the steps it computes).
    Returns dict(log, stages, result, packing, annealed, resumed_from) where resumed_from is
    None or dict(stage=..., aqs_step=...)."""
    pr = protocol
    t_all = time.perf_counter()
    params = dict(pr.as_dict(), seed=int(seed))
    start = frictional_packing(pr.n, pr.phi_start, seed=seed, size_ratio=pr.size_ratio)
    ck = _Checkpoints(store, run, params, start, overwrite, resume) if store is not None else None
    if ck is not None and ck.complete:
        return _stored(ck)
    state = ck.state if ck is not None else None
    stage = state["stage"] if state else 0
    arrays = state["arrays"] if state else {}
    resumed_from = None if state is None else dict(stage=stage, aqs_step=state["last_step"])
    timings = {k[len("timing_"):]: float(v) for k, v in arrays.items() if k.startswith("timing_")}

    bar = None
    obs = list(observers or ())
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(desc="frictional", unit="step", leave=False)
        obs.append(lambda st: (bar.update(1), bar.set_postfix(phi=f"{st.phi:.4f}", eps=f"{st.strain:.4f}")))

    if stage == 0:
        m0 = pr.model if pr.mu_prepare is None else FrictionalModel(**{**pr.model.__dict__, "mu": pr.mu_prepare})
        session = FrictionalSession(start, model=m0, log=log_path)
    else:
        session = FrictionalSession(state["packing"], model=pr.model, log=log_path, restart=state["blob"])
    try:
        with session as s:
            # -- compression
            if stage < 1:
                t = time.perf_counter()
                comp = compress(s, pr.phi_compress, pr.dphi, pr.relax, observers=obs)
                timings["compress"] = time.perf_counter() - t
                if pr.mu_prepare is not None:
                    s.set_friction(pr.model.mu)
                if ck is not None:
                    ck.save(s, "compressed", arrays=dict(_stage_arrays("compress", comp),
                                                         timing_compress=timings["compress"]))
            else:
                comp = _from_arrays(arrays, "compress", LOG_COLUMNS)
            phi_J = jamming_fraction(comp)

            # -- annealing, checkpointed by cycles
            ann = _from_arrays(arrays, "anneal", _ANNEAL_COLUMNS) if stage >= 1 else \
                {k: np.array([]) for k in _ANNEAL_COLUMNS}
            p_end = list(arrays.get("anneal_zero_strain_pressure", []))
            done = int(arrays.get("anneal_cycles_done", 0))
            t = time.perf_counter()
            while stage < 2 and done < pr.cycles:
                one = cyclic_anneal(s, 1, pr.strain_max, pr.anneal_step, pr.relax, pr.affine_history, observers=obs)
                one["step"] = one["step"] + len(ann["step"])
                one["cycle"] = one["cycle"] + done
                ann = {k: np.concatenate([ann[k], one[k]]) if len(ann[k]) else one[k] for k in _ANNEAL_COLUMNS}
                p_end += list(one["zero_strain_pressure"])
                done += 1
                timings["anneal"] = timings.get("anneal", 0.0) + time.perf_counter() - t
                t = time.perf_counter()
                if ck is not None and (done % max(1, int(checkpoint_cycles)) == 0 or done == pr.cycles):
                    ck.save(s, "annealed" if done == pr.cycles else "compressed",
                            arrays=dict(_stage_arrays("anneal", ann), anneal_zero_strain_pressure=np.array(p_end),
                                        anneal_cycles_done=done, timing_anneal=timings["anneal"]))
            ann["zero_strain_pressure"] = np.array(p_end)
            timings.setdefault("anneal", 0.0)

            # -- decompression to P0, checked
            if stage < 3:
                t = time.perf_counter()
                dec = decompress_to_pressure(s, pr.p0, pr.decompress_dphi, pr.p0_rtol, pr.relax)
                timings["decompress"] = time.perf_counter() - t
                s._evaluate()
                if not abs(s.pressure() - pr.p0) <= pr.p0_rtol * pr.p0:
                    raise RuntimeError(f"after decompression P = {s.pressure():.4g} is not within {pr.p0_rtol:g} of "
                                       f"P0 = {pr.p0:g}: the packing is not jammed at P0")
                annealed = s.packing(stage="frictional_annealed", phi_J=phi_J)
                if ck is not None:
                    ck.save(s, "decompressed", arrays=dict(_stage_arrays("decompress", dec),
                                                           timing_decompress=timings["decompress"]),
                            snapshots={"annealed": annealed})
            else:
                dec = _from_arrays(arrays, "decompress", LOG_COLUMNS)
                annealed = ck.st.read_run_packing(ck.run, "annealed")

            # -- AQS, checkpointed every checkpoint_every steps / checkpoint_seconds
            path = pr.aqs_strains(0.0)
            stored = ck.st.read_log(ck.run) if (ck is not None and stage >= 4) else {}
            rows = {k: list(stored.get(k, [])) for k in LOG_COLUMNS}
            first = len(rows["step"])
            if first > 0 and abs(rows["strain"][-1] - s.strain) > 1e-12:
                raise RuntimeError(f"checkpoint at strain {s.strain} but the stored log ends at {rows['strain'][-1]}")
            buf = {k: [] for k in LOG_COLUMNS}
            t_flush = time.monotonic()

            def add(st_):
                for k, v in st_.row().items():
                    rows[k].append(v)
                    buf[k].append(v)

            def flush():
                nonlocal buf, t_flush
                if ck is not None and buf["step"]:
                    ck.save(s, "shearing", rows={k: np.asarray(v) for k, v in buf.items()})
                buf = {k: [] for k in LOG_COLUMNS}
                t_flush = time.monotonic()

            if first == 0:
                s._evaluate()
                st0 = _measure(s, 0, None, time.perf_counter())
                p_start = st0.pressure
                add(st0)
                flush()
            for st_ in iter_strain_path(s, path[max(first, 1):], pr.relax, start_index=max(first, 1),
                                        affine_history=pr.affine_history):
                add(st_)
                for o in obs:
                    o(st_)
                if len(buf["step"]) >= int(checkpoint_every) or time.monotonic() - t_flush >= checkpoint_seconds:
                    flush()
            flush()
            final = s.packing(stage="frictional_sheared")
            phi0 = float(rows["phi"][0])
            p_start = float(rows["pressure"][0])
    finally:
        if bar is not None:
            bar.close()
    curve = {k: np.asarray(v) for k, v in rows.items()}
    timings["aqs"] = float(np.sum(curve["wall_time"]))
    result = dict(phi_J=phi_J, phi0=phi0, pressure0=p_start, n=pr.n, seed=int(seed), cycles=pr.cycles,
                  md_steps_total=int(sum(np.sum(x["md_steps"]) for x in (comp, ann, dec, curve))),
                  timings=timings, wall_time=time.perf_counter() - t_all, resumed_from=resumed_from)
    stages = dict(compress=comp, anneal=ann, decompress=dec)
    if ck is not None:
        ck.st.finish_run(ck.run, result, snapshots={"final": final})
    return dict(log=curve, stages=stages, result=result, packing=final, annealed=annealed, resumed_from=resumed_from)


def _stored(ck: _Checkpoints) -> dict:
    st, run = ck.st, ck.run
    arrays = st.read_arrays(run)
    stages = dict(compress=_from_arrays(arrays, "compress", LOG_COLUMNS),
                  anneal=dict(_from_arrays(arrays, "anneal", _ANNEAL_COLUMNS),
                              zero_strain_pressure=arrays.get("anneal_zero_strain_pressure", np.array([]))),
                  decompress=_from_arrays(arrays, "decompress", LOG_COLUMNS))
    have = st.run_packings(run)
    return dict(log=st.read_log(run), stages=stages, result=st.run_attrs(run)["result"],
                packing=st.read_run_packing(run, "final") if "final" in have else None,
                annealed=st.read_run_packing(run, "annealed") if "annealed" in have else None, resumed_from=None)
