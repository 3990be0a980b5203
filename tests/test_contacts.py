"""Contact network: projected contact-angle distributions (SM S9)."""
import numpy as np
import pytest

from granshear.contacts import contact_angles
from granshear.packing import random_packing
from granshear.quench import quench


@pytest.fixture(scope="module")
def isotropic():
    # coarse steps and no refinement on P0 (it ends at P = 0.58): only an isotropic, well-connected
    # jammed packing is needed here (~590 contacts); 17 minimisations instead of the paper's ~10^3
    return quench(random_packing(200, 3, 0.62, seed=4), 0.3, dphi0=1e-2, dphi_min=1e-4, dphi_p=1e-3,
                  p_rtol=None).packing


def _affine_shear(p, eps):
    pos = p.positions.copy()
    pos[:, 0] += eps * pos[:, 1]
    return p.copy(positions=pos, tilt=[eps * p.box[1], 0.0, 0.0])


def test_isotropic_packing_has_flat_angle_distributions(isotropic):
    """For n isotropic angles n*a2^2 is ~ Exp(1): a2 > 3.5/sqrt(n) has probability ~5e-6."""
    ca = contact_angles(isotropic)
    for pl in ("xy", "xz", "yz"):
        c = ca[pl]
        assert len(c.angles) > 500
        assert c.a2 < 3.5 * c.a2_noise, (pl, c.a2 / c.a2_noise)
        assert np.trapezoid(c.hist, 0.5 * (c.edges[1:] + c.edges[:-1])) == pytest.approx(1.0, rel=0.1)


def test_shear_makes_only_the_xy_plane_anisotropic(isotropic):
    """An affine xy shear strengthens contacts along the compressive axis (135 deg) and opens the
    extensional ones: only the xy projection becomes anisotropic, aligned near 135 deg."""
    # (no rattler removal: an unrelaxed affine strain opens so many contacts that the iterative
    # rattler criterion would remove every particle)
    ca = contact_angles(_affine_shear(isotropic, 0.01), exclude_rattlers=False)
    xy = ca["xy"]
    assert xy.a2 > 6 * xy.a2_noise
    assert np.mod(xy.phase2, np.pi) == pytest.approx(3 * np.pi / 4, abs=0.3)
    for pl in ("xz", "yz"):
        assert ca[pl].a2 < 3.5 * ca[pl].a2_noise, (pl, ca[pl].a2 / ca[pl].a2_noise)


def test_planes_validated():
    p = random_packing(30, 2, 0.8, seed=0)
    assert set(contact_angles(p, planes=("xy",))) == {"xy"}
    with pytest.raises(ValueError, match="does not exist in d = 2"):
        contact_angles(p, planes=("xz",))
    with pytest.raises(ValueError, match="plane must be one of"):
        contact_angles(p, planes=("ab",))
