"""granshear.shear as a package: the same numbers as the single-module code it replaced, the
resume of a run that code stored, `ShearProtocol`, and the step-controller seam.

Fixtures (tests/data/make_shear_reference.py, made with the single-module code of commit
6e8c022): a minimised N = 48 2D packing, its AQS curve to eps = 0.03 in steps of 1e-3 (one
stress drop), a symmetric cycle and a decompression of the sheared state; and a store holding
that AQS run killed after step 15 with rows 0-9 flushed.
"""
import shutil
from pathlib import Path

import numpy as np
import pytest

from granshear import shear
from granshear.lammps_runtime import FireParams
from granshear.packing import Packing
from granshear.store import Store

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def ref():
    z = np.load(DATA / "shear_reference.npz")
    p = Packing(positions=z["positions"], diameters=z["diameters"], box=z["box"], tilt=z["tilt"], d=2)
    return p, z


# NOTE: identical to 1e-12 until commit 6a5da8c, which made `Packing.wrapped` elementwise (the
# LAMMPS data file's positions: the old LAPACK/BLAS round trip changed some of them in the last
# bit, the new one keeps them). FIRE then stops at another point inside the same minimum: measured
# |d sigma| <= 1.6e-11, |d P| <= 1.2e-11 (the mean-residual-force tolerance is 1e-11), energies
# within 2e-14 relative, the stress drop at the same step. The tolerances below are that scale.
ATOL = 5e-11


def test_aqs_same_numbers_as_single_module(ref):
    p, z = ref
    r = shear.aqs(p, 0.03, 1e-3)
    np.testing.assert_array_equal(r.strain, z["aqs_strain"])
    np.testing.assert_allclose(r.stress, z["aqs_stress"], rtol=0, atol=ATOL)
    np.testing.assert_allclose(r.pressure, z["aqs_pressure"], rtol=0, atol=ATOL)
    np.testing.assert_allclose(r.energy, z["aqs_energy"], rtol=1e-12, atol=1e-18)
    drops = np.flatnonzero(np.diff(r.stress) < -1e-6)
    assert drops.size >= 1 and np.array_equal(drops, np.flatnonzero(np.diff(z["aqs_stress"]) < -1e-6))


def test_cycle_and_decompression_same_numbers(ref):
    p, z = ref
    c = shear.cycle(p, 4e-3, 1e-3, symmetric=True)
    np.testing.assert_allclose(c.stress, z["cycle_stress"], rtol=0, atol=ATOL)
    a = shear.aqs(p, 0.03, 1e-3)
    # NOTE: the single-module code never restarted its LAMMPS instance; the package restarts it at
    # every checkpoint (exact resume, granshear.shear.checkpoints: here at steps 0, 50, ..., 400 of
    # 424), which moves FIRE's stopping point inside the same minimum by ~tol (residual force
    # 1e-11). Measured: the same phi path and phi_j, pressures of the jammed states within 4e-7 (near unjamming, where
    # contacts close to opening amplify it). Checked at commit 9850b84 (package, no restarts):
    # identical to 1e-12.
    d = shear.decompress_to_jamming(a.packing)
    np.testing.assert_allclose(d.log["phi"], z["dec_phi"], rtol=0, atol=1e-14)
    # (the last row is the first unjammed state: its minimisation halts at E/N < 1e-13, P ~ 1e-6 is noise)
    np.testing.assert_allclose(d.log["pressure"][:-1], z["dec_pressure"][:-1], rtol=0, atol=1e-6)
    assert d.phi_j == pytest.approx(float(z["dec_phi_j"]), abs=1e-14)


def test_resumes_a_run_stored_by_the_single_module_code(ref, tmp_path):
    """The old partial run (rows 0-9, checkpoint at step 9) resumes under the package with the
    same parameters and finishes the reference curve."""
    p, z = ref
    path = tmp_path / "old.h5"
    shutil.copy(DATA / "old_partial_run.h5", path)
    st = Store(path)
    assert st.run_attrs("aqs")["last_complete_step"] == 9
    r = shear.aqs(p, 0.03, 1e-3, store=st, run="aqs", flush_every=10, flush_seconds=1e9)
    assert r.resumed_from == 9 and r.n_steps == 30
    np.testing.assert_allclose(r.stress, z["aqs_stress"], rtol=0, atol=1e-9)
    assert st.run_attrs("aqs")["complete"]


def test_protocol_object_equals_keywords(ref):
    p, z = ref
    pr = shear.ShearProtocol(step=1e-3, minimizer=FireParams(tol=1e-11))
    r1 = shear.aqs(p, 0.005, protocol=pr)
    r2 = shear.aqs(p, 0.005, 1e-3)
    np.testing.assert_array_equal(r1.stress, r2.stress)
    assert pr.step == 1e-3 and pr.minimizer.tol == 1e-11          # the caller's protocol is not mutated
    built = shear.ShearProtocol.build(pr, tol=1e-9, flush_every=7)
    assert built.minimizer.tol == 1e-9 and built.flush_every == 7 and built.step == 1e-3
    assert pr.minimizer.tol == 1e-11 and pr.flush_every == 50
    with pytest.raises(TypeError, match="unknown shear protocol parameter 'stepp'"):
        shear.ShearProtocol.build(None, stepp=1e-3)
    with pytest.raises(ValueError, match="flush_every"):
        shear.ShearProtocol.build(None, flush_every=0)
    with pytest.raises(ValueError, match="snapshot_every"):
        shear.ShearProtocol.build(None, snapshot_every=-1)


class _Picky(shear.FixedSteps):
    """A controller that first tries a double step from every even index and rejects it: the
    runner must restore the state before each rejected trial, so the curve is the fixed one."""

    name = "picky"

    def __init__(self, step):
        super().__init__(step)
        self.tried, self.rejected = set(), 0

    def next_target(self, step):
        k = step.index
        if k % 2 == 0 and k not in self.tried and k + 2 < len(self.path):
            self.tried.add(k)
            return float(self.path[k + 2])
        return super().next_target(step)

    def review(self, before, after):
        if after.index == before.index + 1 and abs(after.strain - self.path[after.index]) > 1e-15:
            self.rejected += 1
            return False
        return True


def test_controller_seam_rejected_trials_are_undone(ref, monkeypatch):
    p, z = ref
    made = []

    def controller(self):
        made.append(_Picky(self.step))
        return made[-1]

    monkeypatch.setattr(shear.ShearProtocol, "controller", controller)
    r = shear.aqs(p, 0.03, 1e-3)
    assert made[0].rejected >= 10
    np.testing.assert_array_equal(r.strain, z["aqs_strain"])
    np.testing.assert_allclose(r.stress, z["aqs_stress"], rtol=0, atol=1e-9)


_BAD = [
    ("step > max_strain", lambda p: shear.aqs(p, 0.01, 0.02), ValueError, r"step \(0.02\) must not exceed the strain"),
    ("step > cycle leg", lambda p: shear.cycle(p, 0.01, 0.02), ValueError, "shortest leg"),
    ("flush_every 0", lambda p: shear.aqs(p, 0.01, 1e-3, flush_every=0), ValueError, "flush_every"),
    ("flush_every 1.5", lambda p: shear.aqs(p, 0.01, 1e-3, flush_every=1.5), ValueError, "flush_every"),
    ("flush_seconds -1", lambda p: shear.aqs(p, 0.01, 1e-3, flush_seconds=-1), ValueError, "flush_seconds"),
    ("snapshot_every -1", lambda p: shear.aqs(p, 0.01, 1e-3, snapshot_every=-1), ValueError, "snapshot_every"),
    ("k_v inf", lambda p: shear.aqs(p, 0.01, 1e-3, k_v=float("inf")), ValueError, "k_v"),
    ("pair", lambda p: shear.aqs(p, 0.01, 1e-3, pair="exact"), ValueError, "pair"),
    ("minimizer name", lambda p: shear.aqs(p, 0.01, 1e-3, minimizer="newton!"), ValueError, "minimizer must be one of"),
    ("LammpsSession k_v inf", lambda p: __import__("granshear.lammps_runtime", fromlist=["x"]).LammpsSession(
        p, k_v=float("inf")), ValueError, "k_v"),
    ("decompress flush_every 0", lambda p: shear.decompress_to_jamming(p, flush_every=0), ValueError, "flush_every"),
]


@pytest.mark.parametrize("case,call,exc,match", _BAD, ids=[b[0] for b in _BAD])
def test_shear_bad_input_names_the_parameter(ref, case, call, exc, match):
    p, _ = ref
    with pytest.raises(exc, match=match):
        call(p)


def test_log_path_keeps_every_minimisation_across_checkpoint_restarts(ref, tmp_path):
    """A run reopens LAMMPS at every checkpoint (exact resume): the user's log must still hold
    every minimisation of the run (it used to be truncated at each restart), and a resumed run
    appends to it."""
    import re

    p, _ = ref
    log = tmp_path / "lmp.log"

    def counts():
        return [int(m) for m in re.findall(r"Iterations, force evaluations\s*=\s*(\d+)\s+\d+", log.read_text())]

    r = shear.aqs(p, 0.002, 2e-4, flush_every=3, log_path=log)
    assert len(counts()) == r.n_steps == 10
    assert sum(counts()) == int(r.iterations[1:].sum())
    # a resumed run (stored, killed after 6 steps: stop by a raising observer) appends
    log.unlink()
    st = tmp_path / "s.h5"

    def kill(step):
        if step.index == 7:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        shear.aqs(p, 0.002, 2e-4, flush_every=3, log_path=log, store=st, run="r", observers=[kill])
    n_before = len(counts())
    r2 = shear.aqs(p, 0.002, 2e-4, flush_every=3, log_path=log, store=st, run="r")
    assert len(counts()) > n_before >= 6
    np.testing.assert_array_equal(r2.stress, r.stress)
