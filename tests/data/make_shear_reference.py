"""Make tests/data/shear_reference.npz and old_partial_run.h5 with the code of commit 6e8c022
(granshear.shear as one module, before the package split): the fixtures of
tests/test_shear_package.py, which check that the package gives the same numbers and resumes
runs stored before it. Run from the repository root: python tests/data/make_shear_reference.py"""
import shutil
from pathlib import Path

import numpy as np

from granshear import shear
from granshear.lammps_runtime import FireParams, LammpsSession
from granshear.packing import random_packing
from granshear.store import Store

here = Path(__file__).parent
p = random_packing(48, 2, 0.86, seed=1)
with LammpsSession(p) as s:
    s.minimize(FireParams(tol=1e-11))
    p = s.packing()
a = shear.aqs(p, 0.03, 1e-3)
c = shear.cycle(p, 4e-3, 1e-3, symmetric=True)
dec = shear.decompress_to_jamming(a.packing)
np.savez(here / "shear_reference.npz", positions=p.positions, diameters=p.diameters, box=p.box, tilt=p.tilt,
         aqs_strain=a.strain, aqs_stress=a.stress, aqs_pressure=a.pressure, aqs_energy=a.energy,
         aqs_iterations=a.iterations, cycle_strain=c.strain, cycle_stress=c.stress,
         dec_phi=dec.log["phi"], dec_pressure=dec.log["pressure"], dec_phi_j=dec.phi_j)


class Kill(Exception):
    pass


def kill_at(k):
    def obs(st):
        if st.index == k:
            raise Kill
    return obs


path = here / "old_partial_run.h5"
path.unlink(missing_ok=True)
st = Store(path)
try:
    shear.aqs(p, 0.03, 1e-3, store=st, run="aqs", flush_every=10, flush_seconds=1e9, observers=[kill_at(15)])
except Kill:
    pass
print(st.run_attrs("aqs")["last_complete_step"], "steps stored; reference sigma max", a.stress.max(),
      "drops", int(np.sum(np.diff(a.stress) < 0)))
