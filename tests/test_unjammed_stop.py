"""Early stop of certainly-unjammed AQS states (issue 14): ``aqs(..., halt_energy_per_particle=e)``.

Fixture: the N = 48 2D packing of tests/data (P ~ 7, jammed throughout eps <= 0.01), and the same
packing expanded to phi - 0.08 (unjammed: its minimum has E = 0, P = 0).
"""
from pathlib import Path

import numpy as np
import pytest

from granshear import shear
from granshear.packing import Packing

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def packing():
    z = np.load(DATA / "shear_reference.npz")
    return Packing(positions=z["positions"], diameters=z["diameters"], box=z["box"], tilt=z["tilt"], d=2)


def test_jammed_path_is_unchanged_bit_for_bit(packing):
    """E/N stays ~1e-3 here: the halt never fires, so the curve is the paper's protocol's."""
    a = shear.aqs(packing, 0.005, 5e-4)
    b = shear.aqs(packing, 0.005, 5e-4, halt_energy_per_particle=1e-20)
    assert not b.log["halted"].any()
    np.testing.assert_array_equal(a.stress, b.stress)
    np.testing.assert_array_equal(a.iterations, b.iterations)


def test_unjammed_steps_stop_early_and_stay_unjammed(packing):
    """Expanded by 0.02 in phi the packing unjams under shear at the 5th step of 5e-4 (to E = 0): up to
    the first early stop the two runs are the same floats; from there on every step of the early-stop run halts below
    E/N = 1e-20, where P is far below the unjamming criterion (P < 1e-8), as the paper's run's."""
    loose = packing.scaled_to_phi(packing.phi - 0.02)
    full = shear.aqs(loose, 0.005, 5e-4, relax_initial=True)
    early = shear.aqs(loose, 0.005, 5e-4, relax_initial=True, halt_energy_per_particle=1e-20)
    k = int(np.argmax(early.log["halted"]))
    assert k >= 2 and early.log["halted"][k:].all() and not early.log["halted"][:k].any()
    np.testing.assert_array_equal(early.stress[:k], full.stress[:k])
    u = int(np.argmax(full.pressure < 1e-8))     # the paper's run unjams at step u (P ~ 2.8 before)
    assert 2 <= u <= k and full.pressure[u - 1] > 1 and np.all(full.pressure[u:] < 1e-8)
    assert np.all(early.energy[k:] < 1e-20) and np.all(early.pressure[k:] < 1e-8)
    assert early.iterations[k:].sum() < full.iterations[k:].sum()


@pytest.mark.parametrize("bad", [0.0, float("nan"), float("inf"), True])
def test_bad_halt_is_refused_by_name(packing, bad):
    with pytest.raises(ValueError, match="halt_energy_per_particle"):
        shear.aqs(packing, 0.002, 1e-3, halt_energy_per_particle=bad)
