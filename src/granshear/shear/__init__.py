"""Athermal quasi-static (AQS) simple shear, cyclic shear, and volume steps at fixed strain.

Paper: Methods, "Simulation protocol of athermal quasi-static shear"; SM S6 "Reversibility",
"Mechanically trained systems", "Discussion on the configurational entropy" (phi_j(eps)).

Conventions
-----------
- Strain: simple shear in the xy plane, x -> x + eps * y (Lees–Edwards boundaries = a
  triclinic box with tilt xy = eps * L_y). Constant volume. The accumulated strain is
  ``packing.info["strain"]`` (`total_strain`); the tilt itself is kept in the reduced cell by
  lattice flips (`granshear.shear.path`).
- Stress: the paper's sigma = -(1/V) sum_<kl> r_kl,x f_kl,y = -pxy of LAMMPS (positive when the
  packing resists positive shear); P = (1/(d V)) sum r.f. Units k_v / D^(d-1) with length =
  mean diameter; k_v = 1e3 by default (README "Units").

How one AQS step flows (one module each, in order; docs/shear.md):
  `aqs` / `cycle` (entry points: build a `ShearProtocol`, protocol.py)
  -> `runner.run_path` (store, resume, observers) asks the protocol's step controller
     (control.py, `FixedSteps`) for the next strain
  -> `step.shear_step`: `path.apply_strain` (affine increment, tilt flips), then
     `granshear.minimizers.relax` (FIRE to mean residual force < tol), then `step.measure`
  -> the controller reviews the step, the runner hands the `ShearStep` to the observers
     (`runner.Recorder`: rows and checkpoints in the store; progress bar; the caller's).
Every minimisation follows the paper's rule and a failure raises `NotConvergedError`.
"""
from ..minimizers import MINIMIZERS, relax
from .aqs import aqs
from .control import AdaptiveSteps, FixedSteps, StepController
from .cycle import AnnealResult, cycle, mechanical_anneal
from .decompress import DecompressionResult, compress_to_pressure, decompress_to_jamming, paper_decompression_step
from .path import apply_strain, strain_path, total_strain
from .protocol import ShearProtocol
from .results import CycleResult, ShearResult
from .runner import run_path, stored_run
from .step import LOG_COLUMNS, ShearStep, iter_shear, shear_step

_stored_run = stored_run  # the name the frictional pipeline and older callers import

__all__ = ["ShearStep", "ShearResult", "CycleResult", "AnnealResult", "DecompressionResult",
           "strain_path", "total_strain", "relax", "iter_shear", "aqs", "cycle", "mechanical_anneal",
           "decompress_to_jamming", "paper_decompression_step", "compress_to_pressure",
           "ShearProtocol", "StepController", "FixedSteps", "AdaptiveSteps", "MINIMIZERS", "shear_step", "apply_strain", "run_path",
           "LOG_COLUMNS"]
