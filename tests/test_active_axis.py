"""The paper's general model: active axes fixed in the Frenet frame, regularised where the
filament is straight; their exact Jacobians, thresholds, gradients and configuration."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxfil
from jaxfil._io import build, resolve_config

TILTED = (0.6, 0.5, float(np.sqrt(1.0 - 0.61)))


def _shape(n=8, seed=0):
    rng = np.random.default_rng(seed)
    r = jaxfil.helix(n, 4.0, radius=6.0, pitch=30.0)
    return r + 0.3 * jnp.asarray(rng.standard_normal((n, 3)))


def test_the_default_axis_is_the_tangent_model_and_the_general_route_reduces_to_it():
    r = _shape()
    tangent = jaxfil.ActiveFilament(8, stresslet=0.3, self_propulsion=0.1)
    assert not tangent.off_axis
    # any positive multiple of (1, 0, 0) is the tangent model, computed the same way
    same = jaxfil.ActiveFilament(8, stresslet=0.3, self_propulsion=0.1, active_axis=(2, 0, 0))
    assert not same.off_axis
    np.testing.assert_array_equal(same.velocity(r), tangent.velocity(r))
    # the Frenet route with alpha = 1 (set as a parameter) is the same model to round-off
    general = jaxfil.with_parameters(tangent, active_axis=jnp.array([1.0, 0.0, 0.0]))
    assert general.off_axis
    v, v0 = general.velocity(r), tangent.velocity(r)
    np.testing.assert_allclose(v, v0, rtol=0, atol=1e-13 * float(jnp.max(jnp.abs(v0))))


def test_axes_are_the_frenet_axes_where_the_filament_is_curved():
    r = jaxfil.helix(12, 4.0, radius=8.0, pitch=40.0)  # curvature about 0.1 / a
    eps = 1e-5
    p = jaxfil.active_axes(r, jnp.asarray(TILTED), eps)
    t, n, b = jaxfil.frenet_frame(r)
    frenet = TILTED[0] * t + TILTED[1] * n + TILTED[2] * b
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), 1.0, atol=1e-15)
    # interior beads (the ends take their neighbour's normal in both), O(eps^2 / k^2)
    np.testing.assert_allclose(p, frenet, atol=1e-7)
    fil = jaxfil.ActiveFilament(12, stresslet=0.2, active_axis=TILTED, axis_curvature_scale=eps)
    s = fil.stresslets(r)
    pp = np.einsum("ni,nj->nij", p, p)
    np.testing.assert_allclose(s, 0.2 * (pp - np.eye(3) / 3.0), atol=1e-15)


@pytest.mark.parametrize("axis", [(0.6, 0.8, 0.0), (0.0, 0.6, 0.8), (-0.6, 0.0, 0.8)])
def test_axes_turn_continuously_onto_the_tangent_as_the_curvature_vanishes(axis):
    eps = 1e-3
    c = jnp.asarray(axis)
    sign = 1.0 if axis[0] >= 0 else -1.0
    dev = []
    for radius in (1e4, 1e5, 1e6, 1e7):
        r = jaxfil.arc(8, 4.0, radius=radius)
        t = jaxfil.tangents(r)
        p = jaxfil.active_axes(r, c, eps)
        dev.append(float(jnp.max(jnp.linalg.norm(p - sign * t, axis=1))))
        # the first-order tilt off the tangent, (beta k + gamma t x k) / eps
        k = jnp.broadcast_to(jnp.asarray([0.0, 1.0 / radius, 0.0]), t.shape)  # towards +y
        tilt = (axis[1] * k + axis[2] * jnp.cross(t, k)) / eps
        if radius >= 1e6:
            np.testing.assert_allclose(p[2:-2] - sign * t[2:-2], tilt[2:-2], atol=2e-2 * dev[-1])
    # the departure falls linearly with the curvature (a factor 10 per decade)
    np.testing.assert_allclose(np.array(dev[1:]) / np.array(dev[:-1]), 0.1, rtol=0.05)
    straight = jaxfil.straight(8)
    np.testing.assert_allclose(
        jaxfil.active_axes(straight, c, eps), sign * jaxfil.tangents(straight), atol=0
    )
    fil = jaxfil.ActiveFilament(8, stresslet=0.3, active_axis=axis, axis_curvature_scale=eps)
    assert bool(jnp.all(jnp.isfinite(fil.velocity_jacobian(straight))))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"boundary": "free", "self_propulsion": 0.2},
        {"boundary": "tethered"},
        {
            "boundary": "clamped",
            "active_axis": np.tile(TILTED, (8, 1)) * np.array([1, -1] * 4)[:, None],
        },
        {"boundary": "tethered", "hydrodynamics": "local", "self_propulsion": 0.1},
    ],
    ids=["free-motile", "tethered", "clamped-profile", "tethered-local"],
)
def test_off_axis_velocity_jacobian_is_exact(kwargs):
    kwargs = {"active_axis": TILTED, **kwargs}
    fil = jaxfil.ActiveFilament(8, stresslet=0.3, axis_curvature_scale=0.02, **kwargs)
    assert fil.off_axis
    r = _shape()
    exact = fil.velocity_jacobian(r)
    plain = jax.jacfwd(lambda x: fil._constrained(x)[0])(r)
    np.testing.assert_allclose(exact, plain, rtol=0, atol=1e-13 * float(jnp.max(jnp.abs(plain))))


def test_a_mirror_image_with_the_binormal_cosine_reversed_moves_as_the_mirror_image():
    # under a reflection t and n reflect but b = t x n reflects with a sign: the mirror image of
    # a filament with axis (alpha, beta, gamma) is one with (alpha, beta, -gamma)
    mirror = jnp.array([[1.0, 1.0, -1.0]])
    r = _shape(8, 4)
    kw = {"stresslet": 0.3, "self_propulsion": 0.05, "axis_curvature_scale": 0.02}
    left = jaxfil.ActiveFilament(8, active_axis=TILTED, **kw)
    right = jaxfil.ActiveFilament(8, active_axis=TILTED * np.array([1, 1, -1]), **kw)
    v = left.velocity(r)
    np.testing.assert_allclose(right.velocity(r * mirror), v * mirror, atol=1e-15)
    # and it is not the same filament: the chirality shows
    assert float(jnp.max(jnp.abs(left.velocity(r * mirror) - v * mirror))) > 1e-4


def test_off_axis_suspension_velocity_jacobian_is_exact():
    fil = jaxfil.ActiveFilament(5, stresslet=0.3, active_axis=TILTED, axis_curvature_scale=0.02)
    sus = jaxfil.Suspension(fil, 2)
    r = jnp.stack([_shape(5, 1), _shape(5, 2) + jnp.array([[0.0, 14.0, 3.0]])])
    exact = sus.velocity_jacobian(r)
    plain = jax.jacfwd(lambda x: sus._constrained(x)[0])(r)
    np.testing.assert_allclose(exact, plain, rtol=0, atol=1e-13 * float(jnp.max(jnp.abs(plain))))


def test_parameter_derivatives_of_the_velocity_match_central_differences():
    fil = jaxfil.ActiveFilament(6, stresslet=0.3, boundary="tethered", self_propulsion=0.05)
    r = _shape(6, 3)

    def speed2(c, s0):
        f = jaxfil.with_parameters(fil, active_axis=c, stresslet=s0)
        return jnp.sum(f.velocity_unchecked(r) ** 2)

    c, s0 = jnp.asarray(TILTED), 0.3
    grad_c, grad_s = jax.grad(speed2, argnums=(0, 1))(c, s0)
    h = 1e-6
    fd_c = [(speed2(c + h * e, s0) - speed2(c - h * e, s0)) / (2 * h) for e in jnp.eye(3)]
    fd_s = (speed2(c, s0 + h) - speed2(c, s0 - h)) / (2 * h)
    np.testing.assert_allclose(grad_c, fd_c, rtol=1e-6)
    np.testing.assert_allclose(grad_s, fd_s, rtol=1e-7)
    # normalised in `with_parameters`: the derivative along the axis itself vanishes
    assert abs(float(grad_c @ c)) < 1e-10 * float(jnp.linalg.norm(grad_c))


def test_threshold_of_a_tilted_axis_is_continuous_in_the_tilt_and_a_chiral_mode_is_3d():
    base = jaxfil.ActiveFilament(10, boundary="tethered")
    a_0 = jaxfil.stability_threshold(base, (0, 400), n_scan=17).activity_number
    # the joint (y, z) block with alpha = 1 gives the tangent model's threshold
    same = jaxfil.with_parameters(base, active_axis=jnp.array([1.0, 0.0, 0.0]))
    th = jaxfil.stability_threshold(same, (0, 400), n_scan=17)
    np.testing.assert_allclose(th.activity_number, a_0, rtol=1e-5)
    assert th.mode.shape == (10, 2)
    small = []
    for tilt in (1e-7, 1e-6):  # radians, in the t-n plane: the threshold moves linearly
        axis = jnp.array([np.cos(tilt), np.sin(tilt), 0.0])
        tilted = jaxfil.with_parameters(base, active_axis=axis)
        small.append(jaxfil.stability_threshold(tilted, (0, 400), n_scan=17).activity_number)
    shift = np.array(small) - a_0
    assert abs(shift[0]) < 1e-3 * a_0
    np.testing.assert_allclose(shift[1] / shift[0], 10.0, rtol=0.05)
    # a binormal tilt: the unstable mode bends in both transverse directions
    chiral = jaxfil.with_parameters(base, active_axis=jnp.array([np.cos(0.1), 0.0, np.sin(0.1)]))
    th = jaxfil.stability_threshold(chiral, (0, 400), n_scan=17)
    assert th.activity_number < a_0
    share = np.linalg.norm(th.mode, axis=0)
    assert share.min() > 0.1 * share.max()


def test_active_axis_in_the_configuration_and_bad_input():
    cfg = resolve_config(
        {
            "filament": {"n_beads": 6},
            "activity": {"active_axis": [1, 1, 0], "axis_curvature_scale": 0.01},
        }
    )
    fil, _ = build(cfg)
    assert fil.off_axis
    np.testing.assert_allclose(fil.active_axis, [2**-0.5, 2**-0.5, 0.0])
    assert float(fil.axis_curvature_scale) == 0.01
    with pytest.raises(ValueError, match="active_axis"):
        resolve_config({"activity": {"active_axis": [0, 0, 0]}})
    with pytest.raises(ValueError, match="axis_curvature_scale"):
        resolve_config({"activity": {"axis_curvature_scale": -1.0}})
    with pytest.raises(ValueError, match="active_axis"):
        jaxfil.ActiveFilament(6, active_axis=(1.0, 0.0))
    with pytest.raises(ValueError, match="active_axis"):
        jaxfil.ActiveFilament(6, active_axis=np.vstack([np.zeros(3), np.ones((5, 3))]))
    with pytest.raises(ValueError, match="axis_curvature_scale"):
        jaxfil.ActiveFilament(6, active_axis=TILTED, axis_curvature_scale=0.0)
    with pytest.raises(ValueError, match="active_axis"):
        jaxfil.with_parameters(jaxfil.ActiveFilament(6), active_axis=jnp.ones(2))
    assert eqx.tree_equal(
        jaxfil.ActiveFilament(6, active_axis=TILTED), jaxfil.ActiveFilament(6, active_axis=TILTED)
    )


def test_limit_cycle_finds_a_tilted_axis_filament_turning_rigidly_out_of_its_plane():
    """A tethered N = 10 filament (kbar = 1) at 0.9 of its tangent threshold, axis tilted 10 deg
    toward the binormal, reached from a bent start a non-planar shape turning rigidly about the
    pivot (a noiseless run of 1.2e6; the last frame is stored). `limit_cycle(relative=True)`
    through the Frenet-axis Jacobian finds it a relative equilibrium, the turn per period is
    Omega T, and the shape is out of a plane (the tangent model's turning shapes are planar)."""
    import pathlib

    x0 = jnp.asarray(
        np.load(pathlib.Path(__file__).parent / "data" / "tethered_N10_kbar1_tb10_rotating.npy")
    )
    base = jaxfil.ActiveFilament(10, boundary="tethered", stresslet=0.0, bending_rigidity=1.0)
    tilt = np.deg2rad(10.0)
    fil = jaxfil.with_parameters(
        base,
        stresslet=0.9 * 277.8189628 * base.kappa / base.contour_length,
        active_axis=(np.cos(tilt), 0.0, np.sin(tilt)),
    )
    assert fil.off_axis
    cycle = jaxfil.limit_cycle(
        fil, x0, 500.0, relative=True, tol=1e-6, rtol=1e-8, atol=1e-10, throw=False
    )
    assert float(cycle.residual) <= 1e-6 and int(cycle.status) == 2
    turn = np.asarray(jaxfil.angular_velocity(fil, cycle.positions)) * float(cycle.period)
    np.testing.assert_allclose(cycle.rigid_motion[:3], turn, rtol=1e-6)
    origin, normal, _, _ = jaxfil.best_fit_plane(cycle.positions)
    out_of_plane = np.abs((np.asarray(cycle.positions) - origin) @ normal).max()
    assert out_of_plane > 0.05  # 0.11 bead radii; a planar shape has round-off
