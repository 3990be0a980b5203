"""Athermal quasi-static (AQS) simple shear, cyclic shear, and decompression at fixed strain.

Paper: Methods, "Simulation protocol of athermal quasi-static shear"; SM S6 "Reversibility",
"Mechanically trained systems", "Discussion on the configurational entropy" (phi_j(eps)).

Conventions
-----------
- Strain: simple shear in the xy plane, x -> x + eps * y (Lees–Edwards boundaries = a
  triclinic box with tilt xy = eps * L_y). Constant volume.
- Stress: the paper's sigma = -(1/V) sum_<kl> r_kl,x f_kl,y = -pxy of LAMMPS (positive when the
  packing resists positive shear); P = (1/(d V)) sum r.f. Units of k_v / D^(d-1)... with
  length = mean diameter; k_v = 1e3 by default (README "Units").
- Large strains: the box tilt is kept in the reduced cell [-L_x/2, L_x/2] by flips (xy -> xy -
  L_x, the same lattice; see ``lammps_inputs/shear_step.lmp``). The accumulated strain is
  therefore NOT ``Packing.strain`` (= tilt / L_y, the reduced value) but
  ``packing.info["strain"]``; `total_strain` returns it. Flips are counted in
  ``info["tilt_flips"]`` = round((eps L_y - xy) / L_x).

Design: `iter_shear` is a generator that yields one `ShearStep` per strain step (ASE-style
``irun``); logging to the store, checkpoints and progress bars are observers attached by the
runners `aqs` and `cycle`. Every minimisation follows the paper's rule (mean residual force per
particle < tol) and a failure raises `NotConvergedError` (nothing is accepted silently).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, asdict
from typing import Callable, Iterable, Iterator, Optional, Sequence

import numpy as np

from .contacts import coordination
from .lammps_runtime import FireParams, LammpsSession, MinimizeResult, NotConvergedError
from .minimizers import relax, resolve_minimizer as _resolve_minimizer
from .packing import Packing
from .provenance import provenance

__all__ = ["ShearStep", "ShearResult", "CycleResult", "AnnealResult", "DecompressionResult",
           "strain_path", "total_strain", "relax", "iter_shear", "aqs", "cycle", "mechanical_anneal",
           "decompress_to_jamming", "paper_decompression_step", "compress_to_pressure"]

LOG_COLUMNS = ("step", "strain", "stress", "pressure", "energy", "z", "z_nonrattler", "n_rattlers",
               "iterations", "mean_force", "max_force", "wall_time", "flips", "halted")


# ---------------------------------------------------------------------- helpers
def total_strain(packing: Packing) -> float:
    """Accumulated shear strain of a packing: ``info["strain"]`` if it is consistent with the box
    (tilt = eps L_y - m L_x for an integer m), else the reduced ``packing.strain``."""
    eps = packing.info.get("strain") if isinstance(packing.info, dict) else None
    if eps is None:
        return packing.strain
    eps = float(eps)
    m = (eps * packing.box[1] - packing.tilt[0]) / packing.box[0]
    if abs(m - round(m)) > 1e-8:
        return packing.strain
    return eps


def _reduced_tilt(eps: float, lx: float, ly: float):
    """Tilt in the reduced cell for accumulated strain eps, and the number of flips m."""
    m = int(round(eps * ly / lx))
    return eps * ly - m * lx, m


def strain_path(waypoints: Sequence[float], step: float) -> np.ndarray:
    """Strains visited from ``waypoints[0]`` through every waypoint in turn, in steps of at most
    ``step`` (equal steps on each leg; the waypoints themselves are hit exactly).

    >>> strain_path([0, 2e-4, 0], 1e-4)  # array([0, 1e-4, 2e-4, 1e-4, 0])
    Each value is computed as a + (b - a) k / n (no accumulated round-off), so a resumed run
    visits exactly the same strains.
    """
    if not (isinstance(step, (int, float, np.floating)) and math.isfinite(step) and step > 0):
        raise ValueError(f"step (strain increment) must be a finite number > 0, got {step!r}")
    w = [float(x) for x in waypoints]
    if len(w) < 2:
        raise ValueError(f"waypoints must hold a start and at least one target strain, got {waypoints!r}")
    out = [w[0]]
    for a, b in zip(w[:-1], w[1:]):
        if b == a:
            raise ValueError(f"consecutive strain waypoints are equal ({a}): nothing to do on that leg")
        n = max(1, int(math.ceil(abs(b - a) / step - 1e-9)))
        out.extend(a + (b - a) * k / n for k in range(1, n + 1))
    return np.array(out)


# ---------------------------------------------------------------------- one step
@dataclass
class ShearStep:
    """State after one AQS step (or the initial state, ``index`` 0).

    strain: accumulated eps; stress: sigma = -pxy; pressure: P; energy: per particle;
    z / z_nonrattler / n_rattlers: contact numbers (`granshear.contacts.coordination`);
    iterations, mean_force, max_force: of the minimisation; wall_time: seconds for the step;
    flips: lattice flips of the tilt so far; halted: the minimisation stopped early because
    E/N fell below the unjammed threshold (cyclic annealing, decompression).
    """

    index: int
    strain: float
    stress: float
    pressure: float
    energy: float
    z: float
    z_nonrattler: float
    n_rattlers: int
    iterations: int
    mean_force: float
    max_force: float
    wall_time: float
    flips: int
    halted: bool
    packing: Packing = field(repr=False)

    def row(self) -> dict:
        return {"step": self.index, "strain": self.strain, "stress": self.stress, "pressure": self.pressure,
                "energy": self.energy, "z": self.z, "z_nonrattler": self.z_nonrattler,
                "n_rattlers": self.n_rattlers, "iterations": self.iterations, "mean_force": self.mean_force,
                "max_force": self.max_force, "wall_time": self.wall_time, "flips": self.flips,
                "halted": int(self.halted)}


def _measure(session: LammpsSession, index, eps, res: Optional[MinimizeResult], t0, contacts=True) -> ShearStep:
    obs = session.observables()
    L, tilt = session.box()
    m = int(round((eps * L[1] - tilt[0]) / L[0]))
    pk = session.packing(strain=float(eps), tilt_flips=m)
    c = coordination(pk) if contacts else dict(z=np.nan, z_nonrattler=np.nan, n_rattlers=-1)
    return ShearStep(index=int(index), strain=float(eps), stress=obs["shear_stress"], pressure=obs["pressure"],
                     energy=obs["energy_per_particle"], z=c["z"], z_nonrattler=c["z_nonrattler"],
                     n_rattlers=int(c["n_rattlers"]), iterations=0 if res is None else res.iterations,
                     mean_force=obs["mean_force"], max_force=obs["max_force"], wall_time=time.perf_counter() - t0,
                     flips=m, halted=bool(res is not None and res.status == "halted_low_energy"), packing=pk)


def _apply_strain(session: LammpsSession, eps_from: float, eps_to: float):
    """Affine simple-shear step eps_from -> eps_to of box and coordinates, flipping the tilt by a
    lattice vector first when the reduced cell changes (see shear_step.lmp)."""
    L, tilt = session.box()
    m_cur = (eps_from * L[1] - tilt[0]) / L[0]
    if abs(m_cur - round(m_cur)) > 1e-8:
        raise ValueError(f"the box tilt xy = {tilt[0]!r} does not correspond to the strain {eps_from!r} "
                         f"(L = {L.tolist()}): the packing's info['strain'] is inconsistent with its box")
    m_cur = int(round(m_cur))
    xy_new, m_new = _reduced_tilt(eps_to, L[0], L[1])
    flip = m_new - m_cur
    session.run_template("shear_step.lmp", xy_new=float(xy_new), flip=int(flip),
                         xy_flip=float(tilt[0] - flip * L[0]))


def iter_shear(session: LammpsSession, strains: Iterable[float], minimizer: Optional[FireParams] = None,
               start_strain: Optional[float] = None, start_index: int = 1, halt_energy_per_particle: float = -1.0,
               contacts: bool = True) -> Iterator[ShearStep]:
    """Shear the session's packing through ``strains`` (accumulated values), one AQS step each:
    affine increment of box and coordinates, then minimisation. Yields a `ShearStep` after
    every step (index ``start_index``, ``start_index + 1``, ...). The generator does no I/O:
    attach logging, checkpoints and progress bars to what it yields.

    ``start_strain``: accumulated strain of the session's current state (default: from the box,
    assuming no flips). Raises `NotConvergedError` if a minimisation fails.
    """
    p = minimizer or FireParams()
    if start_strain is None:
        L, tilt = session.box()
        start_strain = tilt[0] / L[1]
    eps = float(start_strain)
    for k, target in enumerate(strains):
        t0 = time.perf_counter()
        _apply_strain(session, eps, float(target))
        res = relax(session, p, halt_energy_per_particle)
        eps = float(target)
        yield _measure(session, start_index + k, eps, res, t0, contacts)


# ---------------------------------------------------------------------- results
@dataclass
class ShearResult:
    """A strain path's curve: arrays indexed by step (index 0 = the initial state).

    strain, stress (sigma = -pxy), pressure, energy (per particle), iterations, z,
    z_nonrattler, mean_force, flips (per-step seconds: ``log["wall_time"]``; ``wall_time`` is the
    total); ``packing``: the final state (box tilt set,
    ``info['strain']`` the accumulated strain); ``snapshots``: label -> Packing; ``log``: all
    columns; ``run``/``store_path`` where it was stored (None if not).
    """

    log: dict
    packing: Packing
    snapshots: dict
    params: dict
    wall_time: float
    run: Optional[str] = None
    store_path: Optional[str] = None
    resumed_from: int = -1

    def __getattr__(self, name):
        log = self.__dict__.get("log", {})
        if name in log:
            return log[name]
        raise AttributeError(name)

    @property
    def n_steps(self) -> int:
        return len(self.log["strain"]) - 1

    def summary(self) -> dict:
        lg = self.log
        return dict(n_steps=self.n_steps, strain_final=float(lg["strain"][-1]), stress_final=float(lg["stress"][-1]),
                    stress_max=float(np.max(lg["stress"])), pressure_final=float(lg["pressure"][-1]),
                    iterations_total=int(np.sum(lg["iterations"])),
                    iterations_median=float(np.median(lg["iterations"][1:])) if self.n_steps else 0.0,
                    wall_time=self.wall_time, resumed_from=self.resumed_from)


@dataclass
class CycleResult(ShearResult):
    """A cyclic path; ``residual_stress`` = sigma_before(eps=0) - sigma_after(eps=0) (SM S6)."""

    residual_stress: float = float("nan")
    zero_strain_stress: Optional[np.ndarray] = None

    def summary(self) -> dict:
        out = super().summary()
        out["residual_stress"] = self.residual_stress
        return out


# ---------------------------------------------------------------------- runner with store/resume
def _check_packing(packing):
    if not isinstance(packing, Packing):
        raise TypeError(f"packing must be a granshear.Packing, got {type(packing).__name__}")


def _open_session(packing, k_v, pair, log_path, params, relax_initial, eq_factor, halt=-1.0):
    s = LammpsSession(packing, k_v=k_v, pair=pair, log=log_path)
    try:
        if relax_initial:
            relax(s, params, halt)
        else:
            obs = s.observables()
            unjammed = halt > 0 and obs["energy_per_particle"] < halt
            if obs["mean_force"] > eq_factor * params.tol and not unjammed:
                raise ValueError(
                    f"the packing is not at mechanical equilibrium: mean residual force per particle "
                    f"{obs['mean_force']:.3e} > {eq_factor:g} x tol ({params.tol:.1e}). Quench/minimise it first "
                    "(granshear.quench.quench) or pass relax_initial=True.")
    except BaseException:
        s.close()
        raise
    return s


class _Recorder:
    """Observer: buffers rows in memory and (optionally) in the store with a checkpoint packing
    at every flush, plus labelled snapshots."""

    def __init__(self, store, run, every, seconds, snapshot_labels: dict):
        self.rows = {k: [] for k in LOG_COLUMNS}
        self.snapshots = {}
        self.labels = snapshot_labels  # step index -> label
        self.writer = None
        if store is not None:
            from .store import StepLogWriter

            self.writer = StepLogWriter(store, run, every=every, seconds=seconds)

    def __call__(self, st: ShearStep):
        r = st.row()
        for k in LOG_COLUMNS:
            self.rows[k].append(r[k])
        label = self.labels.get(st.index)
        if label is not None:
            self.snapshots[label] = st.packing
        if self.writer is not None:
            if label is not None:
                self.writer.snapshots[label] = st.packing
            self.writer.add(r, snapshot=("checkpoint", st.packing))

    def flush(self, **kw):
        if self.writer is not None:
            self.writer.flush(**kw)


def _stored_run(store, run, run_params, packing, resume, overwrite, kind=None):
    """The store of a runner and its run: (Store, attrs of an existing run to continue or None
    when it is to be created, overwrite). Refuses a run started with other parameters or from
    another packing (or, if ``kind`` is given, of another kind), and an existing run without
    resume/overwrite. Used by aqs/cycle/decompress_to_jamming and the frictional pipeline."""
    from .store import Store

    st = store if isinstance(store, Store) else Store(store)
    if not run:
        raise ValueError("run (the name of the run in the store) is required when store is given")
    if st.has_run(run) and not overwrite and "initial" not in st.run_packings(run):
        overwrite = True  # killed between creating the run and storing its start: nothing to keep
    if not st.has_run(run) or overwrite:
        return st, None, overwrite
    attrs = st.run_attrs(run)
    if not resume:
        raise FileExistsError(f"{st.path}: run '{run}' exists; pass resume=True to continue it or "
                              "overwrite=True to replace it")
    if kind is not None and attrs.get("kind") != kind:
        raise ValueError(f"{st.path}: run '{run}' is of kind {attrs.get('kind')!r}, not {kind!r}")
    old, new = attrs["params"], _jsonable(run_params)
    if old != new:
        diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
        raise ValueError(f"{st.path}: run '{run}' was started with other parameters (differ: {diff}); "
                         "use another run name or overwrite=True")
    init = st.read_run_packing(run, "initial")
    if init.n != packing.n or not np.allclose(init.positions, packing.positions, atol=1e-12):
        raise ValueError(f"{st.path}: run '{run}' was started from a different packing")
    return st, attrs, overwrite


def _run_path(packing, waypoints, step, *, kind, k_v, pair, minimizer, fire, store, run, snapshot_strains,
              snapshot_every, resume, overwrite, observers, progress, flush_every, flush_seconds, relax_initial,
              halt_energy_per_particle=-1.0, eq_factor=10.0, log_path=None, stop_when=None, extra_params=None):
    _check_packing(packing)
    params = _resolve_minimizer(minimizer, **fire)
    path = strain_path(waypoints, step)
    run_params = dict(kind=kind, waypoints=[float(w) for w in waypoints], step=float(step), k_v=float(k_v),
                      pair=pair, minimizer=asdict(params), halt_energy_per_particle=float(halt_energy_per_particle),
                      n=packing.n, d=packing.d, **(extra_params or {}))
    labels = {}
    snap_strains = sorted(float(x) for x in (snapshot_strains or ()))
    for e in snap_strains:
        k = int(np.argmin(np.abs(path - e)))
        if abs(path[k] - e) > 0.51 * step:
            raise ValueError(f"snapshot strain {e} is not on the strain path {path[0]} .. {path[-1]}")
        labels[k] = f"step{k:07d}"
    if snapshot_every:
        for k in range(0, len(path), int(snapshot_every)):
            labels[k] = f"step{k:07d}"
    labels[len(path) - 1] = "final"

    st_obj = None
    start = 0
    resumed = -1
    initial = packing
    if store is not None:
        st_obj, attrs, overwrite = _stored_run(store, run, run_params, packing, resume, overwrite)
        if attrs is not None:
            if attrs.get("complete"):
                return _result_from_store(st_obj, run, kind, -1)
            last = int(attrs["last_complete_step"])
            if last >= 0:
                initial = st_obj.read_run_packing(run, "checkpoint")
                start = last + 1
                resumed = last
        else:
            st_obj.create_run(run, kind, run_params, overwrite=overwrite,
                              provenance_=provenance(params=run_params))
            st_obj.append_log(run, {}, snapshots={"initial": packing})

    t0 = time.perf_counter()
    rec = _Recorder(st_obj, run, flush_every, flush_seconds, labels)
    obs_list = [rec] + list(observers or ())
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(path), initial=start, desc=kind, unit="step", leave=False)
        obs_list.append(lambda s_: (bar.update(1), bar.set_postfix(eps=f"{s_.strain:.4f}", sigma=f"{s_.stress:.3g}")))
    eps0 = path[start] if start > 0 else total_strain(initial)
    if start == 0 and abs(eps0 - path[0]) > 1e-12:
        raise ValueError(f"the packing is at strain {eps0}, the path starts at {path[0]}")
    session = _open_session(initial, k_v, pair, log_path, params, relax_initial and start == 0, eq_factor,
                            halt_energy_per_particle)
    stopped = False
    try:
        if start == 0:
            first = _measure(session, 0, path[0], None, time.perf_counter())
            for o in obs_list:
                o(first)
            start = 1
        for st in iter_shear(session, path[start:], params, start_strain=path[start - 1], start_index=start,
                             halt_energy_per_particle=halt_energy_per_particle):
            for o in obs_list:
                o(st)
            if stop_when is not None and stop_when(st):
                stopped = True
                rec.snapshots["final"] = st.packing
                if rec.writer is not None:
                    rec.writer.snapshots["final"] = st.packing
                break
        rec.flush()
    finally:
        session.close()
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0
    if st_obj is not None:
        res = _result_from_store(st_obj, run, kind, resumed, finish=True, wall=wall)
        return res
    log = {k: np.asarray(v) for k, v in rec.rows.items()}
    return _make_result(kind, log, rec.snapshots, run_params, wall, None, None, resumed)


def _jsonable(x):
    import json

    from .provenance import to_jsonable

    return json.loads(json.dumps(to_jsonable(x), sort_keys=True))


def _make_result(kind, log, snapshots, params, wall, run, path, resumed):
    final = snapshots.get("final")
    cls = CycleResult if kind in ("cycle", "anneal") else ShearResult
    res = cls(log=log, packing=final, snapshots=snapshots, params=params, wall_time=wall, run=run,
              store_path=path, resumed_from=resumed)
    if cls is CycleResult:
        zero = np.abs(log["strain"]) < 1e-12
        res.zero_strain_stress = log["stress"][zero]
        if zero.sum() >= 2:
            res.residual_stress = float(res.zero_strain_stress[0] - res.zero_strain_stress[-1])
    return res


def _result_from_store(st, run, kind, resumed, finish=False, wall=None):
    log = st.read_log(run)
    labels = [x for x in st.run_packings(run) if x not in ("checkpoint",)]
    snaps = {lab: st.read_run_packing(run, lab) for lab in labels}
    if "final" not in snaps and "checkpoint" in st.run_packings(run):
        snaps["final"] = st.read_run_packing(run, "checkpoint")
    attrs = st.run_attrs(run)
    res = _make_result(kind, log, snaps, attrs["params"], wall if wall is not None else
                       float(np.sum(log.get("wall_time", [0.0]))), run, str(st.path), resumed)
    if finish:
        st.finish_run(run, res.summary())
    return res


# ---------------------------------------------------------------------- public runners
def aqs(packing: Packing, max_strain: float, step: float = 1e-4, *, k_v: float = 1e3, pair: str = "types",
        minimizer=None, store=None, run: Optional[str] = None, snapshot_strains: Sequence[float] = (),
        snapshot_every: Optional[int] = None, resume: bool = True, overwrite: bool = False,
        observers: Sequence[Callable[[ShearStep], None]] = (), progress: bool = False, flush_every: int = 50,
        flush_seconds: float = 30.0, relax_initial: bool = False, log_path=None, **fire) -> ShearResult:
    """AQS simple shear from the packing's strain to ``max_strain`` in steps ``step`` (paper:
    1e-4), constant volume, minimising after every step (FIRE, mean residual force < tol).

    Parameters
    ----------
    packing : a mechanically stable packing (e.g. `granshear.quench.quench(...).packing`);
        ``relax_initial=True`` minimises it first, otherwise an unbalanced one is a ValueError
    max_strain : final accumulated strain (> the start strain; any size, flips are handled)
    minimizer, **fire : a `FireParams`, a min_style ('fire', the paper's; 'cg' = CG with FIRE
        fallback, see `relax`), and/or FireParams fields (tol, dt, tmax, ...)
    store, run : a `granshear.store.Store` (or path) and run name: rows are appended every
        ``flush_every`` steps / ``flush_seconds`` with a checkpoint; a killed run resumes from its
        last complete step when called again with the same arguments (``resume=True``)
    snapshot_strains / snapshot_every : packings kept at those strains / every n steps (labels
        ``step0000123``; the last state is ``final``)
    observers : callables receiving every `ShearStep` (index 0 = initial state)

    Returns a `ShearResult` (``.strain``, ``.stress``, ``.pressure``, ``.energy``,
    ``.iterations``, ... and ``.packing`` = the final sheared state).
    """
    _check_packing(packing)
    eps0 = total_strain(packing)
    if not (isinstance(max_strain, (int, float, np.floating)) and math.isfinite(max_strain)):
        raise ValueError(f"max_strain must be a finite number, got {max_strain!r}")
    if not max_strain > eps0:
        raise ValueError(f"max_strain ({max_strain}) must be larger than the packing's strain ({eps0}): "
                         "for unloading or reversal use granshear.shear.cycle")
    return _run_path(packing, [eps0, float(max_strain)], step, kind="aqs", k_v=k_v, pair=pair, minimizer=minimizer,
                     fire=fire, store=store, run=run, snapshot_strains=snapshot_strains, snapshot_every=snapshot_every,
                     resume=resume, overwrite=overwrite, observers=observers, progress=progress,
                     flush_every=flush_every, flush_seconds=flush_seconds, relax_initial=relax_initial,
                     log_path=log_path)


def cycle(packing: Packing, strain_max: float, step: float = 1e-4, *, cycles: int = 1, symmetric: bool = False,
          waypoints: Optional[Sequence[float]] = None, k_v: float = 1e3, pair: str = "types", minimizer=None,
          store=None, run: Optional[str] = None, snapshot_strains=(), snapshot_every=None, resume=True,
          overwrite=False, observers=(), progress=False, flush_every=50, flush_seconds=30.0,
          relax_initial=False, halt_energy_per_particle: float = -1.0, log_path=None, **fire) -> CycleResult:
    """Cyclic AQS shear at constant volume (SM S6, "Reversibility" and "Mechanically trained").

    ``symmetric=False``: ``cycles`` x (0 -> strain_max -> 0), the reversal test with
    eps_r = strain_max; ``symmetric=True``: ``cycles`` x (0 -> strain_max -> -strain_max -> 0).
    ``waypoints`` overrides both (any path starting at the packing's strain).
    Returns a `CycleResult`; ``residual_stress`` = sigma_before(0) - sigma_after(0), i.e. the
    stress at the first minus at the last visit of eps = 0. Other arguments as `aqs`.
    """
    _check_packing(packing)
    eps0 = total_strain(packing)
    if waypoints is None:
        if not (isinstance(strain_max, (int, float, np.floating)) and strain_max > 0 and math.isfinite(strain_max)):
            raise ValueError(f"strain_max (reversal strain) must be a finite number > 0, got {strain_max!r}")
        if isinstance(cycles, bool) or int(cycles) != cycles or cycles < 1:
            raise ValueError(f"cycles must be an integer >= 1, got {cycles!r}")
        if abs(eps0) > 1e-12:
            raise ValueError(f"cycle() starts at eps = 0; the packing is at {eps0} (pass waypoints explicitly)")
        leg = [strain_max, -strain_max, 0.0] if symmetric else [strain_max, 0.0]
        waypoints = [0.0] + leg * int(cycles)
    else:
        waypoints = [float(w) for w in waypoints]
        if abs(waypoints[0] - eps0) > 1e-12:
            raise ValueError(f"waypoints must start at the packing's strain {eps0}, got {waypoints[0]}")
    return _run_path(packing, waypoints, step, kind="cycle", k_v=k_v, pair=pair, minimizer=minimizer, fire=fire,
                     store=store, run=run, snapshot_strains=snapshot_strains, snapshot_every=snapshot_every,
                     resume=resume, overwrite=overwrite, observers=observers, progress=progress,
                     flush_every=flush_every, flush_seconds=flush_seconds, relax_initial=relax_initial,
                     halt_energy_per_particle=halt_energy_per_particle, log_path=log_path)


# ---------------------------------------------------------------------- compression helpers
def compress_to_pressure(session: LammpsSession, p0: float, dphi: float = 1e-5, params: Optional[FireParams] = None,
                         e_jam: float = 1e-13, max_steps: int = 1_000_000) -> dict:
    """Compress (inflate) in steps ``dphi`` at fixed shape until P >= p0 (paper's last quench
    step), minimising after each. Returns figures of the final state."""
    p = params or FireParams()
    it = 0
    for k in range(max_steps):
        obs = session.observables()
        if obs["pressure"] >= p0 and obs["energy_per_particle"] > e_jam:
            return dict(phi=session.phi(), pressure=obs["pressure"], steps=k, iterations=it)
        session.set_phi(session.phi() + dphi)
        it += relax(session, p, halt_energy_per_particle=e_jam).iterations
    raise NotConvergedError(f"compression did not reach P0 = {p0} in {max_steps} steps of dphi = {dphi}")


# ---------------------------------------------------------------------- mechanical annealing
@dataclass
class AnnealResult:
    """Mechanical annealing by cyclic shear (SM S6): ``cycles`` run, whether the last one stayed
    unjammed throughout, the packing after the cycles (``packing_unjammed``, at phi0) and, if
    ``p0`` was given, compressed to P0 (``packing``, ``pressure``, ``phi``)."""

    cycles: int
    converged: bool
    packing_unjammed: Packing
    packing: Optional[Packing]
    phi: float
    pressure: float
    max_energy_per_cycle: np.ndarray
    log: dict
    wall_time: float


def mechanical_anneal(packing: Packing, strain_max: float = 0.05, step: float = 1e-3, *, max_cycles: int = 1000,
                      e_jam: float = 1e-13, p0: Optional[float] = None, dphi: float = 1e-5, k_v: float = 1e3,
                      pair: str = "types", minimizer=None, progress: bool = False, log_path=None,
                      allow_unconverged: bool = False, **fire) -> AnnealResult:
    """Protocol (i)-(iv) of SM S6 "Mechanically trained systems": cycles
    0 -> strain_max -> -strain_max -> 0 at constant volume with ``step`` (paper: 1e-3, 0.05)
    until the system stays unjammed (E/N < ``e_jam`` = 1e-13) during a whole cycle; then, if
    ``p0`` is given, compress by ``dphi`` (1e-5) to P >= p0. The input is the packing at phi0
    (paper: random configurations compressed to phi0 = 0.66). Minimisations of unjammed states
    stop once E/N < e_jam (they can only end unjammed).

    Not converged (no cycle stayed unjammed within ``max_cycles``): `NotConvergedError` with the
    partial `AnnealResult` as ``.result`` (``converged`` False, ``packing`` None: not compressed),
    per the rule that nothing unconverged is accepted silently. ``allow_unconverged=True``
    returns that case instead, flagged ``converged=False``, compressed to P0 if ``p0`` is given
    (a still-jammed packing may already be above P0: ``pressure`` says where it is)."""
    _check_packing(packing)
    params = _resolve_minimizer(minimizer, **fire)
    if abs(total_strain(packing)) > 1e-12:
        raise ValueError("mechanical_anneal starts at eps = 0")
    path = strain_path([0.0, strain_max, -strain_max, 0.0], step)
    t0 = time.perf_counter()
    emax = []
    log = {k: [] for k in ("cycle", "strain", "stress", "pressure", "energy", "iterations")}
    converged = False
    with LammpsSession(packing, k_v=k_v, pair=pair, log=log_path) as s:
        relax(s, params, e_jam)
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=max_cycles, desc="anneal", unit="cycle", leave=False)
        for c in range(max_cycles):
            e = []
            for st in iter_shear(s, path[1:], params, start_strain=0.0, halt_energy_per_particle=e_jam,
                                 contacts=False):
                e.append(st.energy)
                for k, v in (("cycle", c), ("strain", st.strain), ("stress", st.stress), ("pressure", st.pressure),
                             ("energy", st.energy), ("iterations", st.iterations)):
                    log[k].append(v)
            emax.append(max(e))
            if bar is not None:
                bar.update(1)
                bar.set_postfix(emax=f"{emax[-1]:.2e}")
            if emax[-1] < e_jam:
                converged = True
                break
        if bar is not None:
            bar.close()
        unj = s.packing(strain=0.0, tilt_flips=0)
        out, P = None, float(s.pressure())
        if not converged and not allow_unconverged:
            partial = AnnealResult(cycles=len(emax), converged=False, packing_unjammed=unj, packing=None, phi=s.phi(),
                                   pressure=P, max_energy_per_cycle=np.array(emax),
                                   log={k: np.asarray(v) for k, v in log.items()}, wall_time=time.perf_counter() - t0)
            raise NotConvergedError(f"mechanical annealing did not converge: no cycle stayed unjammed (E/N < e_jam = "
                                    f"{e_jam:g}) in max_cycles = {max_cycles} (largest E/N of the last cycle "
                                    f"{emax[-1] if emax else math.nan:.3e}); raise max_cycles, start at a lower phi, or pass "
                                    "allow_unconverged=True to keep the state flagged converged=False",
                                    result=partial)
        if p0 is not None:
            compress_to_pressure(s, p0, dphi=dphi, params=params, e_jam=e_jam)
            out = s.packing(strain=0.0, tilt_flips=0)
            P = float(s.observables()["pressure"])
        phi = s.phi()
    return AnnealResult(cycles=len(emax), converged=converged, packing_unjammed=unj, packing=out, phi=phi, pressure=P,
                        max_energy_per_cycle=np.array(emax), log={k: np.asarray(v) for k, v in log.items()},
                        wall_time=time.perf_counter() - t0)


# ---------------------------------------------------------------------- decompression at fixed strain
def paper_decompression_step(pressure: float) -> float:
    """SM S6: dphi = -1e-4 (P >= 1), -2.5e-5 (0.3 <= P < 1), -5e-6 (0.03 <= P < 0.3), -1e-6 below
    (pressures in units of k_v = 1e3, as in the paper)."""
    if pressure >= 1.0:
        return -1e-4
    if pressure >= 0.3:
        return -2.5e-5
    if pressure >= 0.03:
        return -5e-6
    return -1e-6


@dataclass
class DecompressionResult:
    """phi_j(eps) by decompression at fixed strain. ``phi_j``: packing fraction of the last
    jammed state (E/N > e_jam); the unjamming point lies in (``phi_unjammed``, ``phi_j``].
    ``packing``: that last jammed state (P ~ 0+, the input of the Edwards/Voronoi analysis);
    ``packing_unjammed``: the first unjammed one. ``log``: phi, pressure, stress, energy, z,
    iterations per step (row 0 = the input).

    ``jammed_input`` False: the input itself was unjammed (E/N < e_jam; sheared small-N states
    near jamming unjam under shear at fixed volume). Then nothing is decompressed: ``phi_j`` is
    NaN (not measured), ``phi_j_lower`` = the input's phi is a *lower bound* (the state is
    unjammed at phi, so its jamming density is above it), ``packing`` is None and
    ``packing_unjammed`` the input. For a jammed input ``phi_j_lower`` = ``phi_unjammed``.
    ``resumed_from``: the last stored step a resumed run continued from (-1: not resumed)."""

    phi_j: float
    phi_unjammed: float
    strain: float
    packing: Optional[Packing]
    packing_unjammed: Packing
    pressure_jammed: float
    log: dict
    steps: int
    wall_time: float
    jammed_input: bool = True
    resumed_from: int = -1

    @property
    def phi_j_lower(self) -> float:
        return self.phi_unjammed

    def summary(self):
        return dict(phi_j=self.phi_j, phi_unjammed=self.phi_unjammed, phi_j_lower=self.phi_j_lower,
                    strain=self.strain, pressure_jammed=self.pressure_jammed, steps=self.steps,
                    wall_time=self.wall_time, jammed_input=self.jammed_input, unjammed=not self.jammed_input)


_DEC_COLUMNS = ("phi", "pressure", "stress", "energy", "z", "iterations")


def _decompression_from_store(st, run, resumed):
    a = st.run_attrs(run)
    r = a["result"]
    log = st.read_log(run)
    snaps = st.run_packings(run)
    jammed_input = bool(r.get("jammed_input", True))
    return DecompressionResult(
        phi_j=float(r["phi_j"]) if r.get("phi_j") is not None else math.nan,
        phi_unjammed=float(r["phi_unjammed"]), strain=float(r["strain"]),
        packing=st.read_run_packing(run, "jammed") if "jammed" in snaps else None,
        packing_unjammed=st.read_run_packing(run, "unjammed"), pressure_jammed=float(r["pressure_jammed"]),
        log={k: np.asarray(v) for k, v in log.items()}, steps=int(r["steps"]), wall_time=float(r["wall_time"]),
        jammed_input=jammed_input, resumed_from=resumed)


def decompress_to_jamming(packing: Packing, *, schedule: Callable[[float], float] = paper_decompression_step,
                          e_jam: float = 1e-13, k_v: float = 1e3, pair: str = "types", minimizer=None,
                          max_steps: int = 1_000_000, store=None, run: Optional[str] = None, resume: bool = True,
                          overwrite: bool = False, flush_every: int = 50, flush_seconds: float = 30.0,
                          progress: bool = False, log_path=None, **fire) -> DecompressionResult:
    """Decompress a (strained) jammed packing quasi-statically at fixed strain until it unjams
    (paper SM S6): each step rescales box, tilt and coordinates affinely by dphi =
    ``schedule(P)`` (< 0; default the paper's pressure-dependent steps), then minimises; stops
    at the first state with E/N < ``e_jam`` (1e-13). The strain xy/L_y is unchanged by the
    rescaling.

    An input that is already unjammed (E/N < e_jam) is not an error: the result has
    ``jammed_input=False``, ``phi_j`` NaN and the lower bound ``phi_j_lower`` = its phi (see
    `DecompressionResult`), so a caller can keep that point as what it is (decision: a sheared
    state that unjammed is a physical outcome, not a failure; NaN keeps it out of any average
    that does not look at the flag). An input off mechanical equilibrium is a ValueError.

    Store and resume (as `aqs`): with ``store`` and ``run`` the log rows are appended every
    ``flush_every`` steps / ``flush_seconds`` with a ``checkpoint`` packing (the current, still
    jammed, state), and at the end both end packings (``jammed``, ``unjammed``) and the result.
    Called again after a kill (or after ``max_steps`` was reached: `NotConvergedError`, rows
    kept) with ``resume=True``, it continues from the last stored step (same run parameters
    and input required; ``max_steps`` counts all steps, stored ones included); a complete run
    is returned from the store. ``overwrite=True`` starts it again."""
    _check_packing(packing)
    params = _resolve_minimizer(minimizer, **fire)
    eps = total_strain(packing)
    rp = dict(kind="decompress", e_jam=float(e_jam), k_v=float(k_v), pair=pair, minimizer=asdict(params),
              strain=float(eps))
    st = None
    start_pk, resumed, log0 = packing, -1, None
    if store is not None:
        st, attrs, overwrite = _stored_run(store, run, rp, packing, resume, overwrite)
        if attrs is not None:
            if attrs.get("complete"):
                return _decompression_from_store(st, run, -1)
            last = int(attrs["last_complete_step"])
            if last >= 0 and "checkpoint" in st.run_packings(run):
                log0 = {k: list(np.asarray(v)) for k, v in st.read_log(run).items() if k in _DEC_COLUMNS}
                start_pk = st.read_run_packing(run, "checkpoint")
                resumed = last
            else:
                overwrite = True  # nothing beyond the input stored: start again
        if resumed < 0:
            st.create_run(run, "decompress", rp, overwrite=overwrite, provenance_=provenance(params=rp))
    t0 = time.perf_counter()
    log = log0 if log0 is not None else {k: [] for k in _DEC_COLUMNS}
    buf = {k: [] for k in _DEC_COLUMNS}  # rows not yet in the store
    last_flush = [time.monotonic()]

    def flush(snapshots, **kw):
        if st is not None:
            st.append_log(run, {k: np.asarray(v) for k, v in buf.items()} if buf["phi"] else {},
                          snapshots=snapshots, **kw)
        for v in buf.values():
            v.clear()
        last_flush[0] = time.monotonic()

    bar = None
    with LammpsSession(start_pk, k_v=k_v, pair=pair, log=log_path) as s:
        obs = s.observables()
        if resumed < 0 and obs["mean_force"] > 10 * params.tol and obs["energy_per_particle"] >= e_jam:
            raise ValueError(f"the packing is not at mechanical equilibrium (mean force {obs['mean_force']:.3e} > "
                             f"10 x tol {params.tol:.1e}); minimise it first")
        m = int(round((eps * s.box()[0][1] - s.box()[1][0]) / s.box()[0][0]))
        info = dict(strain=eps, tilt_flips=m)
        jammed = pk = s.packing(**info)
        P_j = obs["pressure"]
        jammed_input = obs["energy_per_particle"] >= e_jam

        def rec(o, it, p_):
            row = dict(phi=s.phi(), pressure=o["pressure"], stress=o["shear_stress"],
                       energy=o["energy_per_particle"], z=coordination(p_)["z"], iterations=it)
            for k in _DEC_COLUMNS:
                log[k].append(row[k])
                buf[k].append(row[k])

        if resumed < 0:
            rec(obs, 0, pk)
            if jammed_input:
                flush({"initial": packing, "checkpoint": pk})
        elif not jammed_input:
            raise RuntimeError(f"{st.path}: run '{run}': the stored checkpoint is unjammed; pass overwrite=True")
        if jammed_input:
            if progress:
                from tqdm.auto import tqdm

                bar = tqdm(desc="decompress", unit="step", leave=False)
            try:
                for k in range(len(log["phi"]) - 1, max_steps):
                    dphi = float(schedule(obs["pressure"]))
                    if not dphi < 0:
                        raise ValueError(f"schedule({obs['pressure']}) must return a negative dphi, got {dphi}")
                    s.set_phi(s.phi() + dphi)
                    r = relax(s, params, halt_energy_per_particle=e_jam)
                    obs = s.observables()
                    pk = s.packing(**info)
                    rec(obs, r.iterations, pk)
                    if bar is not None:
                        bar.update(1)
                        bar.set_postfix(phi=f"{s.phi():.6f}", P=f"{obs['pressure']:.2e}")
                    if obs["energy_per_particle"] < e_jam:
                        break  # the unjammed row is stored with the result (one transaction, below)
                    jammed, P_j = pk, obs["pressure"]
                    if len(buf["phi"]) >= flush_every or time.monotonic() - last_flush[0] >= flush_seconds:
                        flush({"checkpoint": jammed})
                else:
                    raise NotConvergedError(f"decompression did not unjam in max_steps = {max_steps} steps "
                                            f"(phi = {s.phi():.6f}, P = {obs['pressure']:.3e})"
                                            + (f"; the steps are stored in run '{run}': call again to resume"
                                               if st is not None else ""),
                                            result=dict(phi=s.phi(), pressure=obs["pressure"], steps=max_steps,
                                                        packing=pk))
            except BaseException:
                if st is not None and buf["phi"] and buf["energy"][-1] >= e_jam:
                    flush({"checkpoint": jammed})  # keep the completed (jammed) steps for a resume
                raise
            finally:
                if bar is not None:
                    bar.close()
        unjammed = pk
    L = {k: np.asarray(v) for k, v in log.items()}
    if jammed_input:
        res = DecompressionResult(phi_j=jammed.phi, phi_unjammed=unjammed.phi, strain=eps, packing=jammed,
                                  packing_unjammed=unjammed, pressure_jammed=float(P_j), log=L,
                                  steps=len(L["phi"]) - 1, wall_time=time.perf_counter() - t0, resumed_from=resumed)
        snaps = {"jammed": jammed, "unjammed": unjammed}
    else:
        res = DecompressionResult(phi_j=math.nan, phi_unjammed=packing.phi, strain=eps, packing=None,
                                  packing_unjammed=packing, pressure_jammed=math.nan, log=L, steps=0,
                                  wall_time=time.perf_counter() - t0, jammed_input=False)
        snaps = {"initial": packing, "unjammed": packing}
    flush(snaps, result=res.summary(), complete=True)
    return res
