"""The ActiveFilament model: symmetries, boundary conditions, flow consistency, AD, bad input."""

import _ad_reference as ref
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import fd_jacobian

import jaxfil

N = 10


def wavy(n=N, amplitude=0.8, seed=0):
    """A filament near the rest shape with a random 3D shape perturbation."""
    return jaxfil.straight(n, 4.0, perturbation=amplitude, seed=seed)


# ----------------------------------------------------------------------------------------------
# Symmetry and sign.


@pytest.mark.parametrize("s0", [0.3, -0.3])
def test_straight_free_filament_moves_only_along_its_axis_with_centre_of_mass_at_rest(s0):
    fil = jaxfil.ActiveFilament(n_beads=N, stresslet=s0)
    axis = jnp.array([2.0, -1.0, 2.0]) / 3.0
    r = jnp.arange(N)[:, None] * 4.0 * axis[None] + jnp.array([[1.0, 2.0, 3.0]])
    v = fil.velocity(r)
    scale = np.abs(v).max()
    assert scale > 0
    np.testing.assert_allclose(jnp.cross(v, axis), 0.0, atol=1e-14 * scale)
    np.testing.assert_allclose(jnp.mean(v, axis=0), 0.0, atol=1e-14 * scale)


@pytest.mark.parametrize("s0, sign", [(0.3, +1), (-0.3, -1)])
def test_extensile_lengthens_and_contractile_shortens_a_straight_filament(s0, sign):
    fil = jaxfil.ActiveFilament(n_beads=N, stresslet=s0)
    r = jaxfil.straight(N)
    v = fil.velocity(r)
    rate = (v[-1, 0] - v[0, 0]) / (r[-1, 0] - r[0, 0])  # d(ln end-to-end length)/dt
    assert sign * rate > 0
    # every bond is stretched (extensile) or compressed (contractile)
    bond_rates = v[1:, 0] - v[:-1, 0]
    assert np.all(sign * bond_rates > 0)


def test_passive_straight_rest_shape_is_stationary():
    fil = jaxfil.ActiveFilament(n_beads=N, stresslet=0.0)
    np.testing.assert_allclose(fil.velocity(jaxfil.straight(N)), 0.0, atol=1e-16)


def test_passive_filament_relaxes_its_energy():
    # dU/dt = -F . mu . F < 0 since mu is positive definite
    fil = jaxfil.ActiveFilament(n_beads=N, stresslet=0.0, boundary="free")
    r = wavy()
    du_dt = jnp.sum(jax.grad(fil.energy)(r) * fil.velocity(r))
    assert float(du_dt) < 0


# ----------------------------------------------------------------------------------------------
# Boundary conditions.


@pytest.mark.parametrize("boundary", ["tethered", "clamped"])
@pytest.mark.parametrize("hydrodynamics", ["full", "local"])
def test_pinned_bead_has_exactly_zero_velocity(boundary, hydrodynamics):
    fil = jaxfil.ActiveFilament(
        n_beads=N, stresslet=0.4, boundary=boundary, hydrodynamics=hydrodynamics
    )
    for seed in range(5):
        r = wavy(seed=seed) + jnp.array([[3.0, -1.0, 2.0]])
        v = fil.velocity(r)
        assert np.all(np.asarray(v[0]) == 0.0)
        assert np.abs(v[1:]).max() > 0


def test_tether_force_is_solved_with_hydrodynamic_interactions():
    fil = jaxfil.ActiveFilament(n_beads=N, stresslet=0.4, boundary="tethered")
    free = jaxfil.ActiveFilament(n_beads=N, stresslet=0.4, boundary="free")
    r = wavy()
    a, eta = float(fil.bead_radius), float(fil.viscosity)
    f_c = fil.constraint_force(r)
    # Independent route: the dense mobility applied to the potential forces plus F_c on bead 1.
    mu = jaxfil.mobility_matrix(r, a, eta)
    forces = fil.forces(r).at[0].add(f_c)
    active = jaxfil.velocity_from_stresslets(r, fil.stresslets(r), a)
    v = (mu @ forces.reshape(-1)).reshape(N, 3) + active
    np.testing.assert_allclose(v[0], 0.0, atol=1e-13)
    np.testing.assert_allclose(fil.velocity(r), v.at[0].set(0.0), rtol=1e-11, atol=1e-15)
    # the constraint really acts on the other beads through mu^TT
    assert not np.allclose(fil.velocity(r)[1:], free.velocity(r)[1:], rtol=1e-3)


def test_clamp_restores_first_bond_direction():
    fil = jaxfil.ActiveFilament(n_beads=N, stresslet=0.0, boundary="clamped")
    c, s = np.cos(0.05), np.sin(0.05)
    rot = jnp.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    tilted = jaxfil.straight(N) @ rot.T  # rigid rotation about bead 1, towards +y
    v = fil.velocity(tilted)
    assert float(v[1, 1]) < 0  # bead 2 is pushed back towards the clamp axis
    # a tethered filament feels no restoring torque from a rigid rotation about the pivot
    tethered = jaxfil.ActiveFilament(n_beads=N, stresslet=0.0, boundary="tethered")
    np.testing.assert_allclose(tethered.velocity(tilted), 0.0, atol=1e-15)


def test_clamp_direction_is_configurable():
    d = jnp.array([0.0, 0.0, 2.0])
    fil = jaxfil.ActiveFilament(n_beads=5, stresslet=0.0, boundary="clamped", clamp_direction=d)
    np.testing.assert_allclose(fil.clamp_direction, [0, 0, 1])
    r = jnp.arange(5)[:, None] * jnp.array([[0.0, 0.0, 4.0]])
    np.testing.assert_allclose(fil.velocity(r), 0.0, atol=1e-15)


# ----------------------------------------------------------------------------------------------
# Flow field consistency (two routes to the bead velocity).


@pytest.mark.parametrize("boundary", ["free", "tethered"])
def test_bead_velocity_is_faxen_average_of_filament_flow(boundary):
    fil = jaxfil.ActiveFilament(n_beads=7, stresslet=0.35, boundary=boundary)
    r = wavy(7, amplitude=1.0, seed=4)
    a, eta = float(fil.bead_radius), float(fil.viscosity)
    forces = fil.forces(r).at[0].add(fil.constraint_force(r))
    s = fil.stresslets(r)
    v = fil.velocity(r)
    for n in range(1, 7):
        keep = np.arange(7) != n

        def others_flow(y, keep=keep):
            return (
                jaxfil.flow_from_forces(y[None], r[keep], forces[keep], a, eta)
                + jaxfil.flow_from_stresslets(y[None], r[keep], s[keep], a)
            )[0]

        expected = forces[n] / (6 * np.pi * eta * a) + ref.faxen(others_flow, a, 0)(r[n])
        np.testing.assert_allclose(v[n], expected, rtol=1e-10, atol=1e-15)


def test_filament_flow_is_the_sum_of_its_singularities():
    fil = jaxfil.ActiveFilament(n_beads=7, stresslet=0.2, boundary="tethered")
    r = wavy(7)
    a, eta = fil.bead_radius, fil.viscosity
    points = jnp.array([[5.0, 7.0, 1.0], [-6.0, 2.0, 3.0], [20.0, -9.0, 0.5]])
    forces = fil.forces(r).at[0].add(fil.constraint_force(r))
    want = jaxfil.flow_from_forces(points, r, forces, a, eta) + jaxfil.flow_from_stresslets(
        points, r, fil.stresslets(r), a
    )
    np.testing.assert_allclose(fil.flow(r, points), want, rtol=1e-13)


def test_free_filament_flow_decays_as_a_stresslet():
    fil = jaxfil.ActiveFilament(n_beads=8, stresslet=0.3)
    r = wavy(8)
    d = jnp.array([[0.36, 0.48, 0.8]])
    v1 = fil.flow(r, 1e5 * d)
    v2 = fil.flow(r, 2e5 * d)
    ratio = float(jnp.linalg.norm(v2) / jnp.linalg.norm(v1))
    assert ratio == pytest.approx(0.25, rel=1e-3)  # force-free: no Stokeslet 1/r tail


# ----------------------------------------------------------------------------------------------
# Local hydrodynamics and the special cases of section VI.


def test_local_hydrodynamics_keeps_only_self_mobility():
    fil = jaxfil.ActiveFilament(n_beads=N, stresslet=0.4, hydrodynamics="local")
    r = wavy()
    np.testing.assert_allclose(
        fil.velocity(r), fil.forces(r) / (6 * np.pi * fil.viscosity * fil.bead_radius), rtol=1e-14
    )


def test_jayaraman_model_has_no_faxen_corrections():
    fil = jaxfil.ActiveFilament(n_beads=6, stresslet=0.3, faxen=False)
    r = wavy(6)
    a, eta = 1.0, 1.0 / 6.0
    f = fil.forces(r)
    s = fil.stresslets(r)
    v = f / (6 * np.pi * eta * a)
    for n in range(6):
        for m in range(6):
            if m != n:
                x = r[n] - r[m]
                v = v.at[n].add(ref.oseen(x) @ f[m] / (8 * np.pi * eta))
                v = v.at[n].add(-(7 * a**3 / 6) * ref.grad_oseen_contract(s[m])(x))
    np.testing.assert_allclose(fil.velocity(r), v, rtol=1e-11)


def test_chelakkot_motile_beads_with_local_mobility():
    vs = 0.05
    fil = jaxfil.ActiveFilament(n_beads=N, stresslet=0.0, self_propulsion=vs, hydrodynamics="local")
    r = wavy()
    expected = fil.forces(r) / (6 * np.pi * fil.viscosity) + vs * jaxfil.tangents(r)
    np.testing.assert_allclose(fil.velocity(r), expected, rtol=1e-14)
    # a straight motile filament swims along its axis at v_s
    np.testing.assert_allclose(fil.velocity(jaxfil.straight(N)), [[vs, 0, 0]] * N, rtol=1e-14)


def test_motile_beads_with_full_hydrodynamics_add_quadrupole_flows():
    vs = 0.05
    fil = jaxfil.ActiveFilament(n_beads=N, stresslet=0.0, self_propulsion=vs)
    r = wavy()
    q = vs * jaxfil.tangents(r)
    a, eta = 1.0, 1.0 / 6.0
    expected = (
        jaxfil.velocity_from_forces(r, fil.forces(r), a, eta)
        + q
        + jaxfil.velocity_from_quadrupoles(r, q, a)
    )
    np.testing.assert_allclose(fil.velocity(r), expected, rtol=1e-13)


def test_jiang_hou_tangential_forces_with_passive_hydrodynamics():
    alpha = 0.02
    fil = jaxfil.ActiveFilament(n_beads=N, stresslet=0.0, tangential_force=alpha)
    r = wavy()
    f = -jax.grad(fil.energy)(r) + alpha * jaxfil.tangents(r)
    np.testing.assert_allclose(
        fil.velocity(r), jaxfil.velocity_from_forces(r, f, 1.0, 1.0 / 6.0), rtol=1e-13
    )


# ----------------------------------------------------------------------------------------------
# Activity number.


def test_activity_number_follows_conventions_and_round_trips():
    fil = jaxfil.ActiveFilament(n_beads=32, stresslet=0.3)
    kappa = 0.4 / 4.0
    assert float(fil.activity_number) == pytest.approx(31 * 4.0 * 0.3 / kappa)
    other = jaxfil.ActiveFilament.from_activity_number(12.0, n_beads=48, boundary="tethered")
    assert float(other.activity_number) == pytest.approx(12.0, rel=1e-14)
    assert other.boundary == "tethered" and other.n_beads == 48
    with pytest.raises(ValueError, match="stresslet"):
        jaxfil.ActiveFilament.from_activity_number(12.0, stresslet=0.1)


def test_stresslet_profile_is_per_bead():
    profile = jnp.linspace(0.0, 0.5, N)
    fil = jaxfil.ActiveFilament(n_beads=N, stresslet=profile)
    r = wavy()
    s = fil.stresslets(r)
    t = jaxfil.tangents(r)
    np.testing.assert_allclose(s[3], profile[3] * (jnp.outer(t[3], t[3]) - jnp.eye(3) / 3))
    # traceless to round-off: three O(s0) diagonal terms cancel, to a few ulp of max|s0| = 0.5
    np.testing.assert_allclose(jnp.trace(s, axis1=1, axis2=2), 0.0, atol=4 * 2.2e-16 * 0.5)


def test_bending_rigidity_profile_is_per_joint():
    r = wavy()
    profile = jnp.linspace(0.2, 0.9, N)
    for boundary in ("free", "clamped"):
        fil = jaxfil.ActiveFilament(n_beads=N, bending_rigidity=profile, boundary=boundary)
        # one joint made stiffer changes only the energy of its own angle
        bumped = jaxfil.with_parameters(fil, bending_rigidity=profile.at[4].add(0.5))
        cos4 = jnp.dot(*(jaxfil._geometry.safe_normalize(r[i + 1] - r[i]) for i in (3, 4)))
        np.testing.assert_allclose(bumped.energy(r) - fil.energy(r), 0.5 * (1 - cos4), rtol=1e-12)
        # the last entry has no joint; the first is the clamp's
        tip = jaxfil.with_parameters(fil, bending_rigidity=profile.at[-1].set(7.0))
        base = jaxfil.with_parameters(fil, bending_rigidity=profile.at[0].set(7.0))
        np.testing.assert_allclose(tip.velocity(r), fil.velocity(r), rtol=0, atol=0)
        moved = not np.allclose(base.velocity(r), fil.velocity(r), rtol=1e-12, atol=0)
        assert moved == (boundary == "clamped")
        joints = profile[: N - 1] if boundary == "clamped" else profile[1:-1]
        np.testing.assert_allclose(fil.kappa, jnp.mean(joints) / fil.bond_length, rtol=1e-15)
        # the structured Jacobian takes the profile (against autodiff of the velocity)
        np.testing.assert_allclose(
            fil.velocity_jacobian(r), jax.jacfwd(fil.velocity)(r), rtol=1e-9, atol=1e-12
        )
    # a uniform profile is the scalar model
    uniform = jaxfil.ActiveFilament(n_beads=N, bending_rigidity=jnp.full(N, 0.4))
    np.testing.assert_allclose(
        uniform.velocity(r), jaxfil.ActiveFilament(n_beads=N).velocity(r), rtol=1e-14
    )
    with pytest.raises(ValueError, match="bending_rigidity"):
        jaxfil.ActiveFilament(n_beads=N, bending_rigidity=jnp.ones(N - 1))
    with pytest.raises(ValueError, match="bending_rigidity"):
        jaxfil.ActiveFilament(n_beads=N, bending_rigidity=profile.at[2].set(-0.1))
    with pytest.raises(ValueError, match="uniform `bending_rigidity`"):
        jaxfil.stability_threshold(
            jaxfil.ActiveFilament(n_beads=N, bending_rigidity=profile, boundary="clamped")
        )


# ----------------------------------------------------------------------------------------------
# JAX transformations.


def test_jit_vmap_and_jacfwd_of_velocity_agree_with_direct_and_finite_differences():
    fil = jaxfil.ActiveFilament(n_beads=6, stresslet=0.3, boundary="tethered")
    rs = jnp.stack([wavy(6, seed=s) for s in range(3)])
    direct = jnp.stack([fil.velocity(r) for r in rs])
    np.testing.assert_allclose(jax.jit(jax.vmap(fil.velocity))(rs), direct, rtol=1e-13)
    velocity = eqx.filter_jit(fil.velocity)
    jac = eqx.filter_jit(lambda r: jax.jacfwd(fil.velocity)(r))(rs[0])
    np.testing.assert_allclose(jac, fd_jacobian(velocity, rs[0]), rtol=1e-6, atol=1e-9)
    jac_rev = eqx.filter_jit(lambda r: jax.jacrev(fil.velocity)(r))(rs[0])
    np.testing.assert_allclose(jac_rev, jac, rtol=1e-11, atol=1e-15)
    batched = eqx.filter_jit(lambda r: jax.vmap(jax.jacfwd(fil.velocity))(r))(rs)
    np.testing.assert_allclose(batched[0], jac, rtol=1e-12, atol=1e-16)


def test_grad_with_respect_to_parameters_matches_finite_differences():
    r = wavy(6)

    def loss(params):
        s0, kbar, b0, k = params
        fil = jaxfil.ActiveFilament(
            n_beads=6, stresslet=s0, bending_rigidity=kbar, bond_length=b0, spring_constant=k
        )
        return jnp.sum(fil.velocity(r) ** 2)

    p = jnp.array([0.3, 0.4, 4.0, 1.0])
    g = jax.grad(loss)(p)
    fd = np.array([(loss(p.at[i].add(1e-6)) - loss(p.at[i].add(-1e-6))) / 2e-6 for i in range(4)])
    np.testing.assert_allclose(g, fd, rtol=1e-6)
    # and through the model as a pytree, with a per-bead activity profile
    fil = jaxfil.ActiveFilament(n_beads=6, stresslet=jnp.full(6, 0.3))
    gp = eqx.filter_grad(lambda f: jnp.sum(f.velocity(r) ** 2))(fil).stresslet
    h = 1e-6
    fd_profile = [
        (
            jnp.sum(
                eqx.tree_at(lambda f: f.stresslet, fil, fil.stresslet.at[i].add(h)).velocity(r) ** 2
            )
            - jnp.sum(
                eqx.tree_at(lambda f: f.stresslet, fil, fil.stresslet.at[i].add(-h)).velocity(r)
                ** 2
            )
        )
        / (2 * h)
        for i in range(6)
    ]
    np.testing.assert_allclose(gp, fd_profile, rtol=1e-6)


def test_second_call_with_new_values_does_not_retrace():
    traces = []

    @eqx.filter_jit
    def step(fil, r):
        traces.append(1)
        return fil.velocity(r)

    step(jaxfil.ActiveFilament(n_beads=6, stresslet=0.3), wavy(6, seed=1))
    step(jaxfil.ActiveFilament(n_beads=6, stresslet=0.1, bending_rigidity=0.7), wavy(6, seed=2))
    assert len(traces) == 1


# ----------------------------------------------------------------------------------------------
# Bad input.


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"n_beads": 2}, "n_beads"),
        ({"n_beads": 5.5}, "n_beads"),
        ({"bead_radius": 0.0}, "bead_radius"),
        ({"bead_radius": float("nan")}, "bead_radius"),
        ({"viscosity": -1.0}, "viscosity"),
        ({"bond_length": 0.0}, "bond_length"),
        ({"bond_length": 1.0}, "bond_length"),  # rest shape inside self-avoidance range
        ({"spring_constant": -2.0}, "spring_constant"),
        ({"bending_rigidity": 0.0}, "bending_rigidity"),
        ({"stresslet": float("inf")}, "stresslet"),
        ({"stresslet": jnp.ones(4)}, "stresslet"),
        ({"boundary": "hinged"}, "boundary"),
        ({"hydrodynamics": "none"}, "hydrodynamics"),
        ({"self_avoidance_strength": -1.0}, "self_avoidance_strength"),
        ({"clamp_direction": (0.0, 0.0, 0.0)}, "clamp_direction"),
    ],
)
def test_bad_parameters_raise_value_error_naming_them(kwargs, name):
    with pytest.raises(ValueError, match=f"`{name}`"):
        jaxfil.ActiveFilament(**{"n_beads": 6, **kwargs})


def test_bad_positions_raise():
    fil = jaxfil.ActiveFilament(n_beads=6)
    with pytest.raises(ValueError, match="positions"):
        fil.velocity(jnp.zeros((5, 3)))
    with pytest.raises(ValueError, match="positions"):
        fil.velocity(jaxfil.straight(6).at[2, 1].set(jnp.nan))
    with pytest.raises(eqx.EquinoxRuntimeError, match="non-finite"):
        eqx.filter_jit(fil.velocity)(jaxfil.straight(6).at[2, 1].set(jnp.nan))
    with pytest.raises(eqx.EquinoxRuntimeError, match="coincide"):
        fil.velocity(jaxfil.straight(6).at[3].set(jaxfil.straight(6)[2]))


def test_overlapping_beads_are_regularised_not_nan():
    fil = jaxfil.ActiveFilament(n_beads=6, stresslet=0.3)
    r = jaxfil.straight(6).at[4].set(jnp.array([8.5, 0.5, 0.0]))  # bead 4 overlaps bead 2
    v = fil.velocity(r)
    assert np.all(np.isfinite(v))
    assert np.all(np.isfinite(eqx.filter_jit(lambda q: jax.jacfwd(fil.velocity)(q))(r)))


def test_banded_and_tridiagonal_products_equal_the_dense_products():
    """The Jacobian's two structured products: mobility @ force Jacobian (the bonded band by
    column chunks, one chunk, and two with a part-filled third; the pair forces beyond the
    band by a dense product only when they are nonzero: both branches) and w @ E for the
    tangents' tridiagonal E, against the dense products."""
    from jaxfil._model import _BAND_CHUNK_BEADS, _times_banded, _times_tridiagonal

    rng = np.random.default_rng(5)
    product = jax.jit(_times_banded, static_argnums=2)
    for p in (7, 2 * _BAND_CHUNK_BEADS + 3):
        mobility = jnp.asarray(rng.standard_normal((3 * p, 3 * p)))
        bead = np.arange(p)
        band = (np.abs(bead[:, None] - bead[None, :]) <= 2)[:, None, :, None]
        k = rng.standard_normal((p, 3, p, 3)) * band
        k_contact = k.copy()
        k_contact[1, :, 5, :] = rng.standard_normal((3, 3))  # beads 2 and 6 touch
        for kk in (k, k_contact):
            dense = (mobility @ kk.reshape(3 * p, 3 * p)).reshape(p, 3, p, 3)
            np.testing.assert_allclose(product(mobility, jnp.asarray(kk), 2), dense, atol=1e-13)
    e = np.asarray(jaxfil._geometry._tangent_jacobian(jaxfil.straight(p))[2])
    assert np.all(np.triu(e, 2) == 0) and np.all(np.tril(e, -2) == 0)
    w = rng.standard_normal((3, 3, p, p))
    np.testing.assert_allclose(jax.jit(_times_tridiagonal)(w, e), w @ e, atol=1e-13)


JACOBIAN_CASES = {
    "free": {},
    "tethered": {"boundary": "tethered"},
    "clamped": {"boundary": "clamped"},
    "local": {"hydrodynamics": "local"},
    "no-faxen": {"faxen": False},
    "motile": {"self_propulsion": 0.05},
    "tangential-forces": {"tangential_force": 0.02, "stresslet": 0.0},
    "tethered-local-motile": {
        "boundary": "tethered",
        "hydrodynamics": "local",
        "self_propulsion": 0.03,
    },
    "profile": {"stresslet": jnp.linspace(-0.2, 0.4, 9)},
}


@pytest.mark.parametrize("name", sorted(JACOBIAN_CASES))
def test_structured_jacobian_equals_autodiff_of_plain_velocity(name):
    fil = jaxfil.ActiveFilament(n_beads=9, **{"stresslet": 0.3, **JACOBIAN_CASES[name]})
    r = jaxfil.straight(9, perturbation=0.8, seed=1)
    r = r.at[6].set(r[2] + jnp.array([0.5, 2.0, 0.3]))  # beads 3 and 7 within WCA range
    assert float(fil._self_avoidance_energy(r)) > 0
    # everything jitted: eager op-by-op dispatch of these graphs is slow
    plain = jax.jit(jax.jacfwd(lambda q: fil._constrained(q)[0]))(r)  # no custom rule involved
    scale = np.abs(plain).max()
    fast = eqx.filter_jit(fil.velocity_jacobian)(r)
    np.testing.assert_allclose(fast, plain, rtol=0, atol=1e-14 * scale)
    via_rule = eqx.filter_jit(lambda q: jax.jacfwd(fil.velocity)(q))(r)
    np.testing.assert_allclose(via_rule, plain, rtol=0, atol=1e-14 * scale)
    # reverse mode through the custom rule, and a second derivative through it
    ct = jnp.asarray(np.random.default_rng(0).standard_normal((9, 3)))
    vjp = jax.jit(jax.grad(lambda q: jnp.sum(ct * fil.velocity_unchecked(q))))(r)
    np.testing.assert_allclose(vjp, jnp.einsum("ni,nipj->pj", ct, plain), atol=1e-13)
    if name not in ("free", "tethered"):
        return  # second derivatives: two representative cases keep the compile time down
    d = jnp.asarray(np.random.default_rng(1).standard_normal((9, 3)))

    @jax.jit
    def second_derivatives(q):
        fast = jax.jvp(lambda p: jax.jvp(fil.velocity_unchecked, (p,), (d,))[1], (q,), (d,))[1]
        slow = jax.jvp(
            lambda p: jax.jvp(lambda z: fil._constrained(z)[0], (p,), (d,))[1], (q,), (d,)
        )[1]
        return fast, slow

    second, second_plain = second_derivatives(r)
    np.testing.assert_allclose(second, second_plain, atol=1e-12 * np.abs(second_plain).max())
