"""One AQS step: affine strain increment, minimisation, measurement (Methods, "Simulation
protocol of athermal quasi-static shear").

`shear_step` does exactly one step on a `LammpsSession` and returns a `ShearStep`;
`iter_shear` is the ASE-style generator over a sequence of target strains. Neither does any
I/O: logging, checkpoints and progress bars are observers attached by the runner
(`granshear.shear.runner`). Every minimisation follows the paper's rule (mean residual force
per particle < tol) through `granshear.minimizers.relax`; a failure raises `NotConvergedError`.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Iterable, Iterator, Optional

import numpy as np

from ..contacts import coordination
from ..lammps_runtime import FireParams, LammpsSession, MinimizeResult
from ..minimizers import relax
from ..packing import Packing
from .path import apply_strain, flips_of

__all__ = ["LOG_COLUMNS", "ShearStep", "measure", "shear_step", "iter_shear"]

LOG_COLUMNS = ("step", "strain", "stress", "pressure", "energy", "z", "z_nonrattler", "n_rattlers",
               "iterations", "mean_force", "max_force", "wall_time", "flips", "halted")


@dataclass
class ShearStep:
    """State after one AQS step (or the initial state, ``index`` 0).

    strain: accumulated eps; stress: sigma = -pxy; pressure: P; energy: per particle;
    z / z_nonrattler / n_rattlers: contact numbers (`granshear.contacts.coordination`);
    iterations, mean_force, max_force: of the minimisation; wall_time: seconds for the step;
    flips: lattice flips of the tilt so far; halted: the minimisation stopped early because
    E/N fell below the unjammed threshold (cyclic annealing, decompression); extra: columns of
    the step controller (adaptive steps: fine_index, trials, trial_iterations, event).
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
    extra: dict = field(default_factory=dict, repr=False)  # columns a step controller adds

    def row(self) -> dict:
        return {**self.extra, "step": self.index, "strain": self.strain, "stress": self.stress, "pressure": self.pressure,
                "energy": self.energy, "z": self.z, "z_nonrattler": self.z_nonrattler,
                "n_rattlers": self.n_rattlers, "iterations": self.iterations, "mean_force": self.mean_force,
                "max_force": self.max_force, "wall_time": self.wall_time, "flips": self.flips,
                "halted": int(self.halted)}


def measure(session: LammpsSession, index, eps, res: Optional[MinimizeResult], t0, contacts=True) -> ShearStep:
    """The `ShearStep` of the session's current state at accumulated strain ``eps``."""
    obs = session.observables()
    L, tilt = session.box()
    m = flips_of(eps, L, tilt)
    pk = session.packing(strain=float(eps), tilt_flips=m)
    c = coordination(pk) if contacts else dict(z=np.nan, z_nonrattler=np.nan, n_rattlers=-1)
    return ShearStep(index=int(index), strain=float(eps), stress=obs["shear_stress"], pressure=obs["pressure"],
                     energy=obs["energy_per_particle"], z=c["z"], z_nonrattler=c["z_nonrattler"],
                     n_rattlers=int(c["n_rattlers"]), iterations=0 if res is None else res.iterations,
                     mean_force=obs["mean_force"], max_force=obs["max_force"], wall_time=time.perf_counter() - t0,
                     flips=m, halted=bool(res is not None and res.status == "halted_low_energy"), packing=pk)


def shear_step(session: LammpsSession, eps_from: float, eps_to: float, params: FireParams, index: int,
               halt_energy_per_particle: float = -1.0, contacts: bool = True) -> ShearStep:
    """One AQS step eps_from -> eps_to: affine increment (`apply_strain`), minimisation
    (`granshear.minimizers.relax`), measurement (`measure`)."""
    t0 = time.perf_counter()
    apply_strain(session, float(eps_from), float(eps_to))
    res = relax(session, params, halt_energy_per_particle)
    return measure(session, index, float(eps_to), res, t0, contacts)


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
        st = shear_step(session, eps, float(target), p, start_index + k, halt_energy_per_particle, contacts)
        eps = float(target)
        yield st
