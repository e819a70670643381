"""Potentials and discrete geometry: finite differences, conservation, exact shapes."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import fd_jacobian

import jaxfil


def crumpled(n=10, seed=3, b0=4.0):
    """A random walk of n beads with bonds near b0, some non-neighbours within WCA range."""
    rng = np.random.default_rng(seed)
    steps = rng.standard_normal((n - 1, 3))
    steps *= (b0 * rng.uniform(0.8, 1.2, (n - 1, 1))) / np.linalg.norm(steps, axis=1, keepdims=True)
    return jnp.asarray(np.concatenate([np.zeros((1, 3)), np.cumsum(steps, axis=0)]))


def folded(n=8):
    """A hairpin whose two arms are 2.1 radii apart: self-avoidance is active."""
    half = n // 2
    x = 4.0 * np.arange(half)
    arm1 = np.stack([x, np.zeros(half), np.zeros(half)], 1)
    arm2 = np.stack([x[::-1], 2.1 * np.ones(half), np.zeros(half)], 1)
    return jnp.asarray(np.concatenate([arm1, arm2]))


ENERGIES = {
    "bonds": lambda r: jaxfil.bond_energy(r, 1.3, 4.0),
    "bending": lambda r: jaxfil.bending_energy(r, 0.4),
    "self_avoidance": lambda r: jaxfil.self_avoidance_energy(r, 1.0, 2.0),
    "clamp": lambda r: jaxfil.clamp_energy(r, 0.4, jnp.array([0.0, 0.6, 0.8])),
}


@pytest.mark.parametrize("name", sorted(ENERGIES))
@pytest.mark.parametrize("shape", ["crumpled", "folded"])
def test_forces_equal_finite_differences_of_energy(name, shape):
    r = crumpled() if shape == "crumpled" else folded()
    energy = ENERGIES[name]
    forces = jaxfil.potential_forces(energy, r)
    fd = -fd_jacobian(energy, r)  # the gradient of a scalar
    np.testing.assert_allclose(forces, fd, rtol=1e-6, atol=1e-8 * np.abs(fd).max() + 1e-12)


def test_self_avoidance_is_active_in_folded_shape_and_zero_when_straight():
    assert float(jaxfil.self_avoidance_energy(folded(), 1.0, 2.0)) > 0
    assert float(jaxfil.self_avoidance_energy(jaxfil.straight(10), 1.0, 2.0)) == 0.0


@pytest.mark.parametrize("name", ["bonds", "bending", "self_avoidance"])
@pytest.mark.parametrize("shape", ["crumpled", "folded"])
def test_internal_forces_have_no_net_force_or_torque(name, shape):
    r = crumpled() if shape == "crumpled" else folded()
    f = jaxfil.potential_forces(ENERGIES[name], r)
    scale = np.abs(f).max()
    assert scale > 0
    np.testing.assert_allclose(jnp.sum(f, axis=0), 0.0, atol=1e-13 * scale)
    torque = jnp.sum(jnp.cross(r, f), axis=0)
    np.testing.assert_allclose(torque, 0.0, atol=1e-12 * scale * np.abs(r).max())


def test_wca_is_continuous_with_zero_force_at_cutoff():
    sigma = 2.0
    rc = 2 ** (1 / 6) * sigma

    def u(d):
        r = jnp.array([[0.0, 0, 0], [3.0, 0.5, 0], [d, 0, 0]])  # beads 0 and 2 are non-neighbours
        return jaxfil.self_avoidance_energy(r, 1.0, sigma)

    assert abs(float(u(rc * (1 - 1e-9)))) < 1e-7
    assert float(jax.grad(u)(rc * (1 - 1e-9))) == pytest.approx(0.0, abs=1e-6)
    assert float(u(rc * (1 + 1e-9))) == 0.0
    # WCA at r = sigma: 4 (1 - 1) + 1 = epsilon
    assert float(u(sigma)) == pytest.approx(1.0, rel=1e-12)


def test_bending_energy_of_arc_is_exact():
    n, b0, radius = 12, 4.0, 15.0
    r = jaxfil.arc(n, b0, radius=radius)
    phi = 2 * np.arcsin(b0 / (2 * radius))
    assert float(jaxfil.bending_energy(r, 0.4)) == pytest.approx(0.4 * (n - 2) * (1 - np.cos(phi)))


def test_tangents_follow_conventions():
    r = crumpled(6)
    t = jaxfil.tangents(r)
    np.testing.assert_allclose(t[0], (r[1] - r[0]) / np.linalg.norm(r[1] - r[0]), rtol=1e-14)
    np.testing.assert_allclose(t[-1], (r[-1] - r[-2]) / np.linalg.norm(r[-1] - r[-2]), rtol=1e-14)
    for n in range(1, 5):
        d = r[n + 1] - r[n - 1]
        np.testing.assert_allclose(t[n], d / np.linalg.norm(d), rtol=1e-14)
    np.testing.assert_allclose(jnp.linalg.norm(t, axis=1), 1.0, rtol=1e-14)


def test_arc_has_exact_bonds_and_curvature_pointing_to_centre():
    n, b0, radius = 16, 4.0, 25.0
    r = jaxfil.arc(n, b0, radius=radius)
    np.testing.assert_allclose(jaxfil.bond_lengths(r), b0, rtol=1e-13)
    np.testing.assert_allclose(r[0], 0.0, atol=1e-14)
    np.testing.assert_allclose(r[1] - r[0], [b0, 0, 0], atol=1e-13)
    k = jaxfil.curvature_vectors(r)
    np.testing.assert_allclose(jnp.linalg.norm(k[1:-1], axis=1), 1 / radius, rtol=1e-12)
    np.testing.assert_allclose(k[np.array([0, -1])], 0.0)
    # the centre is at distance `radius` from every bead, along the curvature vector
    centre = r[1:-1] + k[1:-1] * radius**2
    np.testing.assert_allclose(centre, np.broadcast_to(centre[0], centre.shape), atol=1e-10)


def test_helix_has_exact_bonds_and_curvature():
    rho, pitch, b0 = 6.0, 30.0, 4.0
    r = jaxfil.helix(40, b0, radius=rho, pitch=pitch)
    np.testing.assert_allclose(jaxfil.bond_lengths(r), b0, rtol=1e-12)
    c = pitch / (2 * np.pi)
    kappa = rho / (rho**2 + c**2)  # continuous helix; discrete curvature converges to it
    k = jnp.linalg.norm(jaxfil.curvature_vectors(r)[1:-1], axis=1)
    np.testing.assert_allclose(k, k[0], rtol=1e-10)  # uniform
    assert abs(float(k[0]) - kappa) / kappa < 0.02


def test_frenet_frame_is_orthonormal_and_right_handed():
    for r in (jaxfil.helix(20), jaxfil.straight(8), crumpled(9)):
        t, n, b = jaxfil.frenet_frame(r)
        for u in (t, n, b):
            np.testing.assert_allclose(jnp.linalg.norm(u, axis=1), 1.0, rtol=1e-12)
        np.testing.assert_allclose(jnp.sum(t * n, axis=1), 0.0, atol=1e-12)
        np.testing.assert_allclose(jnp.cross(t, n), b, atol=1e-12)


def test_frenet_normal_of_arc_points_to_centre():
    r = jaxfil.arc(10, 4.0, radius=20.0)
    _, n, b = jaxfil.frenet_frame(r)
    k = jaxfil.curvature_vectors(r)
    np.testing.assert_allclose(n[1:-1], k[1:-1] * 20.0, atol=1e-10)
    np.testing.assert_allclose(jnp.abs(b[:, 2]), 1.0, rtol=1e-12)  # planar in xy


def test_straight_perturbation_is_seeded_and_transverse():
    a = jaxfil.straight(10, 4.0, perturbation=0.01, seed=7)
    b = jaxfil.straight(10, 4.0, perturbation=0.01, seed=7)
    c = jaxfil.straight(10, 4.0, perturbation=0.01, seed=8)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    np.testing.assert_allclose(a[:, 0], 4.0 * np.arange(10))
    assert 0.003 < float(jnp.std(a[1:, 1:])) < 0.03


def test_geometry_is_gradient_safe_on_straight_filament():
    r = jaxfil.straight(6)
    geometry = (jaxfil.tangents, jaxfil.curvature_vectors, lambda x: jaxfil.frenet_frame(x)[1])

    @jax.jit  # one program for all of them
    def derivatives(r):
        return [jax.jacfwd(fn)(r) for fn in geometry] + [
            jax.hessian(e)(r) for e in ENERGIES.values()
        ]

    for d in derivatives(r):
        assert np.all(np.isfinite(d))


@pytest.mark.parametrize(
    "call, name",
    [
        (lambda: jaxfil.straight(2), "n_beads"),
        (lambda: jaxfil.straight(5, -1.0), "bond_length"),
        (lambda: jaxfil.straight(5, perturbation=-0.1), "perturbation"),
        (lambda: jaxfil.arc(5, 4.0, radius=1.0), "radius"),
        (lambda: jaxfil.helix(5, 4.0, radius=0.0), "radius"),
    ],
)
def test_bad_shape_arguments_raise(call, name):
    with pytest.raises(ValueError, match=f"`{name}`"):
        call()


def test_closed_form_wca_hessian_equals_autodiff():
    rng = np.random.default_rng(5)
    closed_form = jax.jit(lambda x: jaxfil._potentials.wca_pair_hessian(x, 1.3, 2.0))
    autodiff = jax.jit(jax.hessian(lambda y: jaxfil._potentials.wca_pair_energy(y, 1.3, 2.0)))
    for _ in range(20):
        x = jnp.asarray(rng.standard_normal(3))
        x = x / jnp.linalg.norm(x) * rng.uniform(1.2, 2.4)  # inside and outside the cut-off
        h = closed_form(x)
        want = autodiff(x)
        np.testing.assert_allclose(h, want, rtol=1e-12, atol=1e-12 * np.abs(want).max() + 1e-300)


@pytest.mark.parametrize("profile", [False, True])
@pytest.mark.parametrize("clamped", [False, True])
def test_closed_form_chain_hessian_equals_autodiff(clamped, profile):
    # bonds stretched and compressed, angles up to ~90 degrees: every term of the closed form
    r = jaxfil.straight(8, perturbation=1.2, seed=3)
    k, b0 = 2.5, 4.0
    # a rigidity per joint: every joint's (and the clamp's) own value must reach its terms
    kbar = jnp.linspace(0.3, 1.1, 8) ** 2 if profile else 0.7
    d = jnp.array([0.6, 0.8, 0.0])

    def energy(x):
        u = jaxfil._potentials.bond_energy(x, k, b0) + jaxfil._potentials.bending_energy(x, kbar)
        return u + (jaxfil._potentials.clamp_energy(x, kbar, d) if clamped else 0.0)

    want = jax.jit(jax.hessian(energy))(r)  # (N, 3, N, 3)
    got = jaxfil._potentials.local_energy_hessian(r, k, b0, kbar, d if clamped else None)
    got = jnp.transpose(got, (2, 0, 3, 1))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-13 * np.abs(want).max())


def test_factored_tangent_jacobian_equals_autodiff():
    r = jaxfil.straight(7, perturbation=1.0, seed=4)
    t, q, e = jaxfil._geometry._tangent_jacobian(r)
    np.testing.assert_allclose(t, jaxfil.tangents(r), rtol=0, atol=1e-15)
    want = jax.jacfwd(jaxfil.tangents)(r)  # (N, 3, N, 3)
    got = jnp.einsum("ijm,mp->mipj", q, e)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)
