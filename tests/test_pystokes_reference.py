"""Agreement with PyStokes 2.3.2 (`pystokes.unbounded`) under the CONVENTIONS mapping.

PyStokes takes ~4 minutes to build, so its outputs at two random configurations were computed once
by `tests/data/make_pystokes_reference.py` and committed as `pystokes_2_3_2_reference.npz`; when
`pystokes` is importable the same comparison also runs live.

Mapping (PyStokes's `b` is our `a`; its 2s coefficient is `V^(2s) = a s` in the rigid-body
routines and `s` in the flow routines):

- `mobilityTT/TR/RT/RR`, `flowField1s`: identical to ours.
- `propulsionT2s(S)` = -(ours velocity_from_stresslets(s)) / a and `propulsionR2s` likewise: the
  sign trap of CONVENTIONS. PyStokes's own `flowField2s` has the physical sign and equals our
  `flow_from_stresslets`; our bead velocity is the Faxen average of that flow (tested elsewhere).
- `flowField3t(D)` equals our `flow_from_quadrupoles` with swimming velocity `q = a^2 D / 5`;
  PyStokes's `propulsionT3t(D)` equals our `velocity_from_quadrupoles` with `q = 2 D / 5`, i.e.
  PyStokes 2.3.2's 3t bead velocity is not the Faxen average of its own 3t flow (off by 2/a^2).
"""

import pathlib

import jax.numpy as jnp
import numpy as np
import pytest

import jaxfil

DATA = pathlib.Path(__file__).parent / "data" / "pystokes_2_3_2_reference.npz"
RTOL = 1e-11  # PyStokes uses PI = 3.14159265359 (relative error 7e-14)


def _cases():
    ref = np.load(DATA)
    return [{k[5:]: ref[k] for k in ref.files if k.startswith(f"cfg{i}_")} for i in (0, 1)]


@pytest.fixture(params=[0, 1], ids=["a=1,eta=1/6", "a=1.3,eta=0.7"])
def case(request):
    return _cases()[request.param]


def _inputs(c):
    return (
        jnp.asarray(c["positions"]),
        float(c["radius"]),
        float(c["eta"]),
        jnp.asarray(c["field_points"]),
    )


def test_mobilities_match_pystokes(case):
    r, a, eta, _ = _inputs(case)
    F, T = jnp.asarray(case["F"]), jnp.asarray(case["T"])
    np.testing.assert_allclose(jaxfil.velocity_from_forces(r, F, a, eta), case["mobilityTT"], RTOL)
    np.testing.assert_allclose(jaxfil.velocity_from_torques(r, T, a, eta), case["mobilityTR"], RTOL)
    np.testing.assert_allclose(
        jaxfil.angular_velocity_from_forces(r, F, a, eta), case["mobilityRT"], RTOL
    )
    np.testing.assert_allclose(
        jaxfil.angular_velocity_from_torques(r, T, a, eta), case["mobilityRR"], RTOL
    )


def test_stresslet_kernels_match_pystokes_up_to_its_sign_trap(case):
    r, a, eta, points = _inputs(case)
    s = jnp.asarray(case["S"])
    np.testing.assert_allclose(
        jaxfil.velocity_from_stresslets(r, s, a), -a * case["propulsionT2s"], RTOL
    )
    np.testing.assert_allclose(
        jaxfil.angular_velocity_from_stresslets(r, s, a), -a * case["propulsionR2s"], RTOL
    )
    np.testing.assert_allclose(
        jaxfil.flow_from_stresslets(points, r, s, a), case["flowField2s"], RTOL
    )


def test_force_flow_matches_pystokes(case):
    r, a, eta, points = _inputs(case)
    F = jnp.asarray(case["F"])
    np.testing.assert_allclose(
        jaxfil.flow_from_forces(points, r, F, a, eta), case["flowField1s"], RTOL
    )


def test_quadrupole_kernels_match_pystokes_normalisations(case):
    r, a, eta, points = _inputs(case)
    D = jnp.asarray(case["D"])
    np.testing.assert_allclose(
        jaxfil.flow_from_quadrupoles(points, r, a**2 * D / 5, a), case["flowField3t"], RTOL
    )
    np.testing.assert_allclose(
        jaxfil.velocity_from_quadrupoles(r, 2 * D / 5, a), case["propulsionT3t"], RTOL
    )


def test_live_pystokes_if_installed(case):
    pystokes = pytest.importorskip("pystokes")
    if getattr(pystokes, "__version__", None) != "2.3.2":
        pytest.skip("the mapping is that of PyStokes 2.3.2")
    r, a, eta, _ = _inputs(case)
    n = r.shape[0]
    rbm = pystokes.unbounded.Rbm(radius=a, particles=n, viscosity=eta)
    v = np.zeros(3 * n)
    rbm.mobilityTT(v, np.asarray(r).T.ravel().copy(), np.asarray(case["F"]).T.ravel().copy())
    np.testing.assert_allclose(
        v.reshape(3, -1).T, jaxfil.velocity_from_forces(r, jnp.asarray(case["F"]), a, eta), RTOL
    )
