"""Hydrodynamic kernels: RPY properties, closed forms against autodiff, Faxen consistency."""

import _ad_reference as ref
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import random_configuration, random_traceless_symmetric

import jaxfil

A, ETA = 1.3, 0.7  # deliberately not the defaults a = 1, eta = 1/6


def two_beads(x):
    """Source bead at the origin, receiving bead at x."""
    return jnp.stack([jnp.zeros(3), jnp.asarray(x)])


def random_separations(rng, n, rmin, rmax):
    d = rng.standard_normal((n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return d * rng.uniform(rmin, rmax, size=(n, 1))


# ----------------------------------------------------------------------------------------------
# RPY mobility.


def test_mobility_matrix_is_symmetric_and_matches_velocity_from_forces(rng):
    r = jnp.asarray(random_configuration(rng, 9, A, 2.2 * A))
    f = jnp.asarray(rng.standard_normal((9, 3)))
    mu = jaxfil.mobility_matrix(r, A, ETA)
    np.testing.assert_allclose(mu, mu.T, rtol=0, atol=1e-15)
    np.testing.assert_allclose(
        mu @ f.reshape(-1), jaxfil.velocity_from_forces(r, f, A, ETA).reshape(-1), rtol=1e-13
    )


def test_self_mobility_is_stokes_drag():
    r = jnp.zeros((1, 3))
    f = jnp.array([[0.3, -1.0, 2.0]])
    v = jaxfil.velocity_from_forces(r, f, A, ETA)
    np.testing.assert_allclose(v, f / (6 * np.pi * ETA * A), rtol=1e-15)
    w = jaxfil.angular_velocity_from_torques(r, f, A, ETA)
    np.testing.assert_allclose(w, f / (8 * np.pi * ETA * A**3), rtol=1e-15)


@pytest.mark.parametrize("min_sep", [2.05, 0.3])  # well separated, and heavily overlapping
def test_mobility_is_positive_definite(rng, min_sep):
    for trial in range(20):
        n = 12
        box = 1.2 * A * n ** (1 / 3) if min_sep < 2 else None
        r = jnp.asarray(random_configuration(rng, n, A, min_sep * A, box=box))
        mu = np.asarray(jaxfil.mobility_matrix(r, A, ETA))
        np.testing.assert_allclose(mu, mu.T, atol=1e-15)
        assert np.linalg.eigvalsh(mu).min() > 0, trial
        grand = np.asarray(jaxfil.rotation_mobility_matrix(r, A, ETA))
        np.testing.assert_allclose(grand, grand.T, atol=1e-15)
        assert np.linalg.eigvalsh(grand).min() > 0, trial
    if min_sep < 2:  # the configurations really did overlap
        d = np.linalg.norm(r[:, None] - r[None], axis=-1) + 10 * np.eye(n)
        assert d.min() < 2 * A


def test_rpy_tends_to_oseen_far_away(rng):
    for x in random_separations(rng, 5, 1e3, 1e4):
        mu = jaxfil.mobility_matrix(two_beads(x), A, ETA)[3:, :3]
        oseen = ref.oseen(jnp.asarray(x)) / (8 * np.pi * ETA)
        # relative difference is the Faxen term, O((a / r)^2)
        err = np.abs(mu - oseen).max() / np.abs(oseen).max()
        assert err < 3 * (A / np.linalg.norm(x)) ** 2


def test_overlap_corrected_mobilities_are_continuous_at_contact():
    xh = jnp.array([0.48, -0.6, 0.64])
    for f in (
        lambda r: jaxfil.mobility_matrix(r, A, ETA),
        lambda r: jaxfil.rotation_mobility_matrix(r, A, ETA),
    ):
        inside = f(two_beads(2 * A * (1 - 1e-12) * xh))
        outside = f(two_beads(2 * A * (1 + 1e-12) * xh))
        np.testing.assert_allclose(inside, outside, rtol=1e-9, atol=1e-12)


def test_onsager_symmetry_of_translation_rotation_coupling(rng):
    r = jnp.asarray(random_configuration(rng, 6, A, 2.5 * A))
    f = jnp.asarray(rng.standard_normal((6, 3)))
    t = jnp.asarray(rng.standard_normal((6, 3)))
    # <T, mu^RT F> == <F, mu^TR T>
    lhs = jnp.sum(t * jaxfil.angular_velocity_from_forces(r, f, A, ETA))
    rhs = jnp.sum(f * jaxfil.velocity_from_torques(r, t, A, ETA))
    np.testing.assert_allclose(lhs, rhs, rtol=1e-13)
    grand = jaxfil.rotation_mobility_matrix(r, A, ETA)
    n = 6
    np.testing.assert_allclose(
        grand[3 * n :, : 3 * n] @ f.reshape(-1),
        jaxfil.angular_velocity_from_forces(r, f, A, ETA).reshape(-1),
        rtol=1e-12,
    )
    np.testing.assert_allclose(
        grand[3 * n :, 3 * n :] @ t.reshape(-1),
        jaxfil.angular_velocity_from_torques(r, t, A, ETA).reshape(-1),
        rtol=1e-12,
    )


# ----------------------------------------------------------------------------------------------
# Closed forms against automatic differentiation of G with the Faxen Laplacians.


def _coupling(fn, x, value):
    """Velocity of bead 1 (at x) due to `value` on bead 0 (at the origin) only."""
    r = two_beads(x)
    values = jnp.stack([jnp.asarray(value), jnp.zeros_like(jnp.asarray(value))])
    return fn(r, values)[1]


def _flow(fn, x, value):
    return fn(jnp.asarray(x)[None], jnp.zeros((1, 3)), jnp.asarray(value)[None])[0]


CASES = {
    "mu_TT": (
        lambda r, v: jaxfil.velocity_from_forces(r, v, A, ETA),
        lambda v: ref.rpy_velocity(v, A, ETA),
        "vector",
        "bead",
    ),
    "mu_RT": (
        lambda r, v: jaxfil.angular_velocity_from_forces(r, v, A, ETA),
        lambda v: lambda x: 0.5 * ref.curl(ref.stokeslet_flow(v, A, ETA))(x),
        "vector",
        "bead",
    ),
    "mu_TR": (
        lambda r, v: jaxfil.velocity_from_torques(r, v, A, ETA),
        lambda v: ref.rotlet_flow(v, ETA),
        "vector",
        "bead",
    ),
    "mu_RR": (
        lambda r, v: jaxfil.angular_velocity_from_torques(r, v, A, ETA),
        lambda v: lambda x: 0.5 * ref.curl(ref.rotlet_flow(v, ETA))(x),
        "vector",
        "bead",
    ),
    "pi_T_2s": (
        lambda r, v: jaxfil.velocity_from_stresslets(r, v, A),
        lambda v: ref.stresslet_velocity(v, A),
        "tensor",
        "bead",
    ),
    "pi_R_2s": (
        lambda r, v: jaxfil.angular_velocity_from_stresslets(r, v, A),
        lambda v: lambda x: 0.5 * ref.curl(ref.stresslet_flow(v, A))(x),
        "tensor",
        "bead",
    ),
    "pi_T_3t": (
        lambda r, v: jaxfil.velocity_from_quadrupoles(r, v, A),
        lambda v: ref.faxen(ref.quadrupole_flow(v, A), A, 0),
        "vector",
        "bead",
    ),
    "flow_1s": (
        lambda p, r, v: jaxfil.flow_from_forces(p, r, v, A, ETA),
        lambda v: ref.stokeslet_flow(v, A, ETA),
        "vector",
        "flow",
    ),
    "flow_2s": (
        lambda p, r, v: jaxfil.flow_from_stresslets(p, r, v, A),
        lambda v: ref.stresslet_flow(v, A),
        "tensor",
        "flow",
    ),
    "flow_3t": (
        lambda p, r, v: jaxfil.flow_from_quadrupoles(p, r, v, A),
        lambda v: ref.quadrupole_flow(v, A),
        "vector",
        "flow",
    ),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_closed_form_kernel_equals_autodiff_of_green_function(name, rng):
    fn, reference, kind, where = CASES[name]
    reference_at = jax.jit(lambda v, x: reference(v)(x))  # nested autodiff: compile it once
    rmin = 2.0 * A if where == "bead" else 1.0 * A
    for x in random_separations(rng, 8, rmin * 1.0001, 12 * A):
        value = (
            rng.standard_normal(3) if kind == "vector" else random_traceless_symmetric(rng, 1)[0]
        )
        got = _coupling(fn, x, value) if where == "bead" else _flow(fn, x, value)
        want = reference_at(jnp.asarray(value), jnp.asarray(x))
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())


# ----------------------------------------------------------------------------------------------
# Faxen consistency: bead velocities are F^0 averages of the flow of the other beads.


def _others(r, values, n):
    keep = np.arange(r.shape[0]) != n
    return r[keep], values[keep]


@pytest.mark.parametrize("kind", ["forces", "stresslets", "quadrupoles"])
def test_bead_velocity_is_faxen_average_of_flow_of_other_beads(kind, rng):
    n_beads = 7
    r = jnp.asarray(random_configuration(rng, n_beads, A, 2.3 * A))
    if kind == "forces":
        values = jnp.asarray(rng.standard_normal((n_beads, 3)))
        velocity = jaxfil.velocity_from_forces(r, values, A, ETA) - values / (6 * np.pi * ETA * A)
        flow = lambda p, rr, vv: jaxfil.flow_from_forces(p, rr, vv, A, ETA)
    elif kind == "stresslets":
        values = jnp.asarray(random_traceless_symmetric(rng, n_beads))
        velocity = jaxfil.velocity_from_stresslets(r, values, A)
        flow = lambda p, rr, vv: jaxfil.flow_from_stresslets(p, rr, vv, A)
    else:
        values = jnp.asarray(rng.standard_normal((n_beads, 3)))
        velocity = jaxfil.velocity_from_quadrupoles(r, values, A)
        flow = lambda p, rr, vv: jaxfil.flow_from_quadrupoles(p, rr, vv, A)
    for n in range(n_beads):
        rr, vv = _others(r, values, n)
        field = lambda y: flow(y[None], rr, vv)[0]
        faxen_average = ref.faxen(field, A, 0)(r[n])
        np.testing.assert_allclose(velocity[n], faxen_average, rtol=1e-11, atol=1e-14)


@pytest.mark.parametrize("kind", ["forces", "stresslets"])
def test_bead_angular_velocity_is_half_the_vorticity(kind, rng):
    n_beads = 6
    r = jnp.asarray(random_configuration(rng, n_beads, A, 2.3 * A))
    if kind == "forces":
        values = jnp.asarray(rng.standard_normal((n_beads, 3)))
        omega = jaxfil.angular_velocity_from_forces(r, values, A, ETA)
        flow = lambda p, rr, vv: jaxfil.flow_from_forces(p, rr, vv, A, ETA)
    else:
        values = jnp.asarray(random_traceless_symmetric(rng, n_beads))
        omega = jaxfil.angular_velocity_from_stresslets(r, values, A)
        flow = lambda p, rr, vv: jaxfil.flow_from_stresslets(p, rr, vv, A)
    for n in range(n_beads):
        rr, vv = _others(r, values, n)
        vorticity = ref.curl(lambda y: flow(y[None], rr, vv)[0])(r[n])
        np.testing.assert_allclose(omega[n], 0.5 * vorticity, rtol=1e-11, atol=1e-14)


# ----------------------------------------------------------------------------------------------
# Signs and limits.


def test_extensile_stresslets_push_coaxial_beads_apart():
    axis = jnp.array([0.0, 0.6, 0.8])
    r = jnp.stack([jnp.zeros(3), 5.0 * A * axis])
    tt = jnp.outer(axis, axis) - jnp.eye(3) / 3
    for s0, sign in ((0.2, +1.0), (-0.2, -1.0)):
        s = jnp.stack([s0 * tt, s0 * tt])
        v = jaxfil.velocity_from_stresslets(r, s, A)
        separation_rate = jnp.dot(v[1] - v[0], axis)
        assert sign * separation_rate > 0
        # the pair moves symmetrically, along the axis only
        np.testing.assert_allclose(v[0], -v[1], atol=1e-16)
        np.testing.assert_allclose(jnp.cross(v[1], axis), 0.0, atol=1e-16)


def test_stresslet_flow_decays_as_inverse_square(rng):
    s = jnp.asarray(random_traceless_symmetric(rng, 1))
    d = jnp.array([[0.3, -0.5, 0.81]])
    v1 = jaxfil.flow_from_stresslets(1e3 * d, jnp.zeros((1, 3)), s, A)
    v2 = jaxfil.flow_from_stresslets(2e3 * d, jnp.zeros((1, 3)), s, A)
    np.testing.assert_allclose(v2, v1 / 4, rtol=1e-5)


def test_kernels_are_gradient_safe_at_coincident_and_overlapping_beads(rng):
    r = jnp.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.5, 0.1, 0.0], [4.0, 0.0, 1.0]])
    f = jnp.asarray(rng.standard_normal((4, 3)))
    s = jnp.asarray(random_traceless_symmetric(rng, 4))
    fns = [
        lambda r: jaxfil.velocity_from_forces(r, f, A, ETA),
        lambda r: jaxfil.velocity_from_forces(r, f, A, ETA, faxen=False),
        lambda r: jaxfil.velocity_from_torques(r, f, A, ETA),
        lambda r: jaxfil.angular_velocity_from_forces(r, f, A, ETA),
        lambda r: jaxfil.angular_velocity_from_torques(r, f, A, ETA),
        lambda r: jaxfil.velocity_from_stresslets(r, s, A),
        lambda r: jaxfil.velocity_from_stresslets(r, s, A, faxen=False),
        lambda r: jaxfil.angular_velocity_from_stresslets(r, s, A),
        lambda r: jaxfil.velocity_from_quadrupoles(r, f, A),
        lambda r: jaxfil.flow_from_forces(r, r, f, A, ETA),
        lambda r: jaxfil.flow_from_stresslets(r, r, s, A),
        lambda r: jaxfil.flow_from_quadrupoles(r, r, f, A),
        lambda r: jaxfil.mobility_matrix(r, A, ETA),
    ]

    @jax.jit  # one program for all of them: compiling 39 small ones costs more
    def values_and_derivatives(r):
        return [
            (fn(r), jax.jacfwd(fn)(r), jax.grad(lambda r: jnp.sum(fn(r) ** 2))(r)) for fn in fns
        ]

    for fn_outputs in values_and_derivatives(r):
        for out in fn_outputs:
            assert np.all(np.isfinite(out))


def test_active_regularisation_is_continuous_at_contact(rng):
    s = jnp.asarray(random_traceless_symmetric(rng, 2))
    q = jnp.asarray(rng.standard_normal((2, 3)))
    xh = jnp.array([0.0, 0.6, 0.8])
    for fn in (
        lambda r: jaxfil.velocity_from_stresslets(r, s, A),
        lambda r: jaxfil.angular_velocity_from_stresslets(r, s, A),
        lambda r: jaxfil.velocity_from_quadrupoles(r, q, A),
    ):
        inside = fn(two_beads(2 * A * (1 - 1e-12) * xh))
        outside = fn(two_beads(2 * A * (1 + 1e-12) * xh))
        np.testing.assert_allclose(inside, outside, rtol=1e-9)
        np.testing.assert_allclose(fn(two_beads(jnp.zeros(3))), 0.0, atol=0)


@pytest.mark.parametrize(
    "call",
    [
        lambda: jaxfil.velocity_from_forces(jnp.zeros((3, 2)), jnp.zeros((3, 2)), 1.0, 1.0),
        lambda: jaxfil.velocity_from_forces(jnp.zeros((3, 3)), jnp.zeros((4, 3)), 1.0, 1.0),
        lambda: jaxfil.velocity_from_forces(jnp.zeros((3, 3)), jnp.zeros((3, 3)), -1.0, 1.0),
        lambda: jaxfil.velocity_from_forces(jnp.zeros((3, 3)), jnp.zeros((3, 3)), 1.0, 0.0),
        lambda: jaxfil.velocity_from_stresslets(jnp.zeros((3, 3)), jnp.zeros((3, 3)), 1.0),
        lambda: jaxfil.flow_from_forces(
            jnp.zeros((3,)), jnp.zeros((3, 3)), jnp.zeros((3, 3)), 1, 1
        ),
        lambda: jaxfil.mobility_matrix(jnp.full((3, 3), jnp.nan), 1.0, 1.0),
    ],
)
def test_bad_arguments_raise_value_error_naming_them(call):
    with pytest.raises(ValueError, match=r"`(r|F|s|a|eta|points)`"):
        call()


@pytest.mark.parametrize("faxen", [True, False])
def test_closed_form_pair_jacobians_on_a_pair_table(faxen):
    """The components-leading closed forms on a whole `(3, N, N)` table equal `jax.jacfwd` of
    the one-pair kernels, pair by pair, at separations inside and outside contact (and 0)."""
    from jaxfil import _hydro as hydro

    rng = np.random.default_rng(11)
    n, a, eta = 6, 1.0, 1.0 / 6.0
    r = jnp.asarray(rng.uniform(-3.0, 3.0, (n, 3)))  # many pairs closer than 2a
    x = r.T[:, :, None] - r.T[:, None, :]
    f = jnp.asarray(rng.standard_normal((n, 3)))
    t = jnp.asarray(rng.standard_normal((n, 3)))
    t = t / jnp.linalg.norm(t, axis=1, keepdims=True)
    s0 = jnp.asarray(rng.uniform(-1.0, 1.0, n))
    g_f, mu = hydro._force_pair_jacobians(x, f.T[:, None, :], a, eta, faxen=faxen)
    g_s, k_t = hydro._stresslet_tangent_pair_jacobians(x, t.T[:, None, :], s0[None], a, faxen)

    def k_force(xx, ff):
        return hydro._pair_velocity_from_force(xx, ff, a, eta, faxen=faxen)

    def k_stress(xx, tt, ss):
        return hydro._pair_velocity_from_stresslet(
            xx, ss * (jnp.outer(tt, tt) - jnp.eye(3) / 3.0), a, faxen=faxen
        )

    pairs = jnp.asarray([(i, m) for i in range(n) for m in range(n) if i != m])

    @jax.jit
    def reference(i, m):
        xx = r[i] - r[m]
        return (
            jax.jacfwd(k_force)(xx, f[m]),
            jax.jacfwd(k_force, 1)(xx, f[m]),
            jax.jacfwd(k_stress)(xx, t[m], s0[m]),
            jax.jacfwd(k_stress, 1)(xx, t[m], s0[m]),
        )

    want = jax.vmap(reference)(pairs[:, 0], pairs[:, 1])
    got = [q[..., pairs[:, 0], pairs[:, 1]] for q in (g_f, mu, g_s, k_t)]
    assert float(jnp.min(jnp.linalg.norm(x[:, pairs[:, 0], pairs[:, 1]], axis=0))) < 2 * a
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(jnp.moveaxis(g, -1, 0), w, rtol=0, atol=1e-13 * np.abs(w).max())
