"""The 2D frictional granular model of SM S8: contact law in LAMMPS, damped-dynamics minimiser,
and its protocols (compression, cyclic-shear annealing, decompression to P0, AQS shear).

See docs/frictional.md; `model` holds the force law and the minimiser, `protocols` the stages.
"""
from .model import (FrictionalModel, FrictionalSession, NotConvergedError, RelaxParams, RelaxResult,
                    contact_force_reference, frictional_packing, grain_masses, tangential_step)
from .pipeline import prepare_and_shear

__all__ = ["FrictionalModel", "FrictionalSession", "NotConvergedError", "RelaxParams", "RelaxResult",
           "contact_force_reference", "frictional_packing", "grain_masses", "tangential_step",
           "prepare_and_shear"]
