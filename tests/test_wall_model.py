"""`ActiveFilament(fluid="wall")`: the filament above a no-slip wall, and the CLI's `[fluid]`."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_wall import _half_plane_flux

import jaxfil
import jaxfil.wall as wall
from jaxfil._io import build, resolve_config
from jaxfil._model import wall_energy


def _shape(n, seed=0, base=2.05, lean=0.3):
    """A bent filament rising from height `base` (bead 1 inside the wall potential's range)."""
    rng = np.random.default_rng(seed)
    r = np.c_[np.zeros(n), np.zeros(n), base + 4.0 * np.arange(n)]
    r[1:] += rng.normal(scale=lean, size=(n - 1, 3))
    r[2, 2] = 1.9  # a bead within the wall potential's range too (gap 0.9 < 2^(1/6) a)
    r[2, 0] += 4.0
    return jnp.asarray(r)


# clamped only (20 s of compiling each): its Jacobian is the free one's (pairs and images)
# plus the pin's response, and a tethered pin takes the clamped one's code path
@pytest.mark.parametrize("boundary", ["clamped"])
def test_velocity_jacobian_is_exact(boundary):
    fil = jaxfil.ActiveFilament(
        n_beads=5, boundary=boundary, fluid="wall", stresslet=0.2, self_propulsion=0.05
    )
    r = _shape(5)
    ref = jax.jacfwd(fil._constrained_velocity)(r)
    np.testing.assert_allclose(
        fil.velocity_jacobian(r), ref, rtol=0, atol=1e-14 * np.abs(ref).max()
    )


def test_velocity_is_the_wall_kernels_with_the_pin_force():
    """Second route: the wall kernels applied to the potential forces plus the pin's force,
    and the stresslets; the pin force found is the one that stops bead 1."""
    fil = jaxfil.ActiveFilament(n_beads=5, boundary="tethered", fluid="wall", stresslet=0.2)
    r = _shape(5, seed=1)
    a, eta = 1.0, 1.0 / 6.0
    f = fil.forces(r).at[0].add(fil.constraint_force(r))
    v = wall.velocity_from_forces(r, f, a, eta) + wall.velocity_from_stresslets(
        r, fil.stresslets(r), a
    )
    assert np.abs(v[0]).max() < 1e-14
    np.testing.assert_allclose(fil.velocity(r), v.at[0].set(0.0), atol=1e-14)


def test_wall_potential_forces_and_range():
    fil = jaxfil.ActiveFilament(n_beads=5, fluid="wall", wall_strength=2.0, wall_range=0.9)
    r = _shape(5)
    u = lambda p: wall_energy(p, 2.0, 0.9, 1.0)  # noqa: E731
    free = jaxfil.ActiveFilament(n_beads=5)
    np.testing.assert_allclose(fil.forces(r) - free.forces(r), -jax.grad(u)(r), atol=1e-12)
    gaps = np.asarray(r[:, 2]) - 1.0
    inside = gaps < 2 ** (1 / 6) * 0.9
    np.testing.assert_array_equal(inside, [False, False, True, False, False])
    assert float(u(r)) > 0
    assert float(u(r.at[2, 2].set(3.0))) == 0.0


def test_lifted_far_from_the_wall_the_unbounded_model_returns():
    un = jaxfil.ActiveFilament(n_beads=5, stresslet=0.2, boundary="tethered")
    wa = jaxfil.ActiveFilament(n_beads=5, stresslet=0.2, boundary="tethered", fluid="wall")
    r = _shape(5, seed=2).at[2, 2].set(9.0)
    lift = [r + jnp.array([[0.0, 0.0, h]]) for h in (1e3, 2e3)]
    d = [np.abs(wa.velocity(x) - un.velocity(x)).max() for x in lift]
    np.testing.assert_allclose(d[0] / d[1], 2.0, rtol=2e-2)


def test_ito_drift_is_the_divergence_of_the_wall_mobility():
    """Free filament: kT div mu, non-zero at the wall; checked against central differences."""
    fil = jaxfil.ActiveFilament(n_beads=3, fluid="wall", stresslet=0.0)
    r = jnp.asarray([[0.0, 0.0, 2.5], [4.0, 0.3, 3.0], [8.0, -0.2, 3.8]])
    drift = np.asarray(fil.ito_drift(r, 0.7)).ravel()
    eps, div = 1e-5, np.zeros(9)
    for j in range(9):
        e = np.zeros(9)
        e[j] = eps
        plus = np.asarray(wall.mobility_matrix(r + e.reshape(3, 3), 1.0, 1 / 6))
        minus = np.asarray(wall.mobility_matrix(r - e.reshape(3, 3), 1.0, 1 / 6))
        div += (plus - minus)[:, j] / (2 * eps)
    np.testing.assert_allclose(drift, 0.7 * div, rtol=1e-6, atol=1e-12)
    assert np.abs(drift).max() > 1e-3  # towards larger mobility, away from the wall


def test_bad_input():
    with pytest.raises(ValueError, match="`fluid` must be one of"):
        jaxfil.ActiveFilament(fluid="channel")
    with pytest.raises(ValueError, match="needs `hydrodynamics='full'`"):
        jaxfil.ActiveFilament(fluid="wall", hydrodynamics="local")
    fil = jaxfil.ActiveFilament(n_beads=5, fluid="wall")
    r = _shape(5).at[3, 2].set(0.5)
    with pytest.raises(ValueError, match="bead 3 .*z = 0.5"):
        fil.velocity(r)
    with pytest.raises(ValueError, match="positions0.*bead 3"):
        jaxfil.simulate(fil, r, 10.0)
    with pytest.raises(ValueError, match="free"):
        jaxfil.stability_threshold(fil)


def test_config_builds_a_cilium_standing_on_the_wall():
    config = resolve_config(
        {
            "filament": {"n_beads": 6, "boundary": "clamped"},
            "fluid": {"fluid": "wall", "wall_range": 0.8},
            "initial": {"height": 2.5, "perturbation": 0.0},
        }
    )
    fil, r0 = build(config)
    assert fil.fluid == "wall" and float(fil.wall_range) == 0.8
    np.testing.assert_allclose(fil.clamp_direction, [0, 0, 1])
    np.testing.assert_allclose(r0, np.c_[np.zeros((6, 2)), 2.5 + 4.0 * np.arange(6)], atol=1e-14)
    fil_u, r_u = build(resolve_config({"filament": {"n_beads": 6}}))
    assert fil_u.fluid == "unbounded" and float(r_u[0, 2]) == 0.0
    with pytest.raises(ValueError, match="fluid"):
        resolve_config({"fluid": {"fluid": "channel"}})


def _cilium(n, perturbation, seed=0):
    """A cilium standing on the wall from height 3a, kicked sideways (x, y) above its base."""
    rng = np.random.default_rng(seed)
    r = np.c_[np.zeros((n, 2)), 3.0 + 4.0 * np.arange(n)]
    r[2:, :2] += rng.normal(scale=perturbation, size=(n - 2, 2))
    return jnp.asarray(r)


def test_simulate_at_the_wall_two_solvers_agree():
    """Two routes to a cilium's motion at the wall, explicit Runge-Kutta methods of orders 5
    and 8 at tight tolerances; the base stays pinned and every bead above the wall. (The
    implicit default and derivatives through the solve go through `velocity_jacobian`, exact
    above; compiling them at the wall takes 1-3 minutes, too long for this suite.)"""
    import diffrax

    fil = jaxfil.ActiveFilament(n_beads=5, boundary="clamped", fluid="wall", stresslet=0.5)
    r0 = _cilium(5, 0.6)
    kw = {"n_saves": 3, "rtol": 1e-9, "atol": 1e-11}
    a = jaxfil.simulate(fil, r0, 30.0, solver=diffrax.Tsit5(), **kw).positions
    b = jaxfil.simulate(fil, r0, 30.0, solver=diffrax.Dopri8(), **kw).positions
    moved = np.abs(a[-1] - r0).max()
    assert moved > 0.1 and a[:, :, 2].min() > 1.0
    np.testing.assert_allclose(a, b, atol=1e-7 * moved)
    np.testing.assert_array_equal(a[:, 0], np.broadcast_to(r0[0], (3, 3)))  # pinned


def _tethered_trimer_gibbs_samples(fil, z1, kt, m, seed):
    """Exact Boltzmann samples of a passive tethered trimer above the wall (bead 1 at height
    `z1`, no bending or self-avoidance to speak of), by rejection: both bonds drawn from their
    free distribution (length density ~ l^2 exp(-k (l - b0)^2 / 2kT), isotropic direction),
    accepted with probability exp(-(U_wall(z2) + U_wall(z3)) / kT) <= 1."""
    b0, k = float(fil.bond_length), float(fil.spring_constant)
    rng = np.random.default_rng(seed)
    out, total = [], 0
    while total < m:
        n = 4 * m
        lmax = b0 + 7 * np.sqrt(kt / k)
        ell = b0 + rng.normal(size=(n, 2)) * np.sqrt(kt / k)
        ok = np.all((ell > 0) & (ell < lmax) & (rng.random((n, 2)) < (ell / lmax) ** 2), axis=1)
        u = rng.normal(size=(n, 2, 3))
        u /= np.linalg.norm(u, axis=-1, keepdims=True)
        r = np.zeros((n, 3, 3))
        r[:, 0, 2] = z1
        r[:, 1] = r[:, 0] + ell[:, :1] * u[:, 0]
        r[:, 2] = r[:, 1] + ell[:, 1:] * u[:, 1]
        r[:, 1:, 2] = np.maximum(r[:, 1:, 2], 1.0 + 1e-3)  # clipped ones are rejected below
        u_wall = jax.vmap(lambda x: wall_energy(x, 1.0, 1.0, 1.0))(jnp.asarray(r))
        ok &= rng.random(n) < np.exp(-np.asarray(u_wall) / kt)
        out.append(r[ok])
        total += int(ok.sum())
    return jnp.asarray(np.concatenate(out)[:m])


def test_passive_filament_at_the_wall_keeps_the_boltzmann_distribution_stationary():
    """The Brownian drift `velocity + ito_drift` averages to zero over the Boltzmann
    distribution: the mean probability flux vanishes, which is the condition for the Gibbs
    distribution to be stationary (for the constrained mobility D, E[D F + kT div D] =
    kT int div(D p) = 0). Exact samples of a tethered trimer next to the wall, 4 standard
    errors; without the Ito drift the mean is a flux towards the wall, rejected at > 6.
    (experiments/wall_brownian_heights.py runs the dynamics itself against the Boltzmann
    marginals of the heights.)"""
    kt, m = 1.0, 16384
    fil = jaxfil.ActiveFilament(
        n_beads=3,
        boundary="tethered",
        fluid="wall",
        stresslet=0.0,
        bond_length=2.5,
        spring_constant=2.0,
        bending_rigidity=1e-8,  # > 0 is required; its Boltzmann weight is 1 to 2e-8
        self_avoidance_strength=0.0,
    )
    r = _tethered_trimer_gibbs_samples(fil, 3.0, kt, m, seed=0)
    assert float(r[:, 1:, 2].min()) < 2.1  # samples in the layer where the mobility varies

    def drifts(x):
        return fil.velocity_unchecked(x), fil.ito_drift(x, kt)

    v, ito = (np.asarray(x)[:, 1:] for x in jax.jit(jax.vmap(drifts))(r))
    for name, x in (("velocity + Ito drift", v + ito), ("velocity alone", v)):
        mean, se = x.mean(0), x.std(0, ddof=1) / np.sqrt(m)
        if name == "velocity alone":
            assert np.all(mean[:, 2] < -6 * se[:, 2]), (name, mean, se)
        else:
            np.testing.assert_array_less(np.abs(mean), 4 * se, err_msg=name)
    assert np.all(ito.mean(0)[:, 2] > 0)  # away from the wall, where the mobility is larger


def test_volume_flux_of_a_cilium_is_the_flux_of_its_flow_and_differentiable():
    """A bent, active, motile cilium: `volume_flux` against quadrature of `flow` (all of the
    filament's singularities, the pin's force included) over a half-plane beside it; its
    derivative in a stresslet profile (forward mode) against central differences."""
    r = _cilium(6, 1.5, seed=3)
    s0 = jnp.linspace(0.2, 0.6, 6)

    def model(profile):
        return jaxfil.ActiveFilament(
            n_beads=6, boundary="clamped", fluid="wall", stresslet=profile, self_propulsion=0.05
        )

    fil = model(s0)
    q = float(fil.volume_flux(r))
    quad = _half_plane_flux(lambda p: fil.flow(r, p), 9.0, (1.0, 0.0, 0.0), scale=20.0)
    assert abs(q) > 1e-2
    np.testing.assert_allclose(quad, q, rtol=1e-9)
    jac = jax.jacfwd(lambda p: model(p).volume_flux(r))(s0)
    h = 1e-6
    flux = lambda p: float(model(p).volume_flux(r))  # noqa: E731
    fd = [(flux(s0.at[i].add(h)) - flux(s0.at[i].add(-h))) / (2 * h) for i in range(6)]
    np.testing.assert_allclose(jac, fd, rtol=1e-6, atol=1e-9 * np.abs(fd).max())
    with pytest.raises(ValueError, match="needs `fluid='wall'`"):
        jaxfil.ActiveFilament(n_beads=6).volume_flux(r)


# ----------------------------------------------------------------------------------------------
# Carpets: suspensions of pinned filaments, at the wall.


@pytest.mark.parametrize(("fluid", "boundary"), [("wall", "clamped"), ("unbounded", "tethered")])
def test_suspension_of_one_pinned_filament_is_the_filament(fluid, boundary):
    fil = jaxfil.ActiveFilament(n_beads=5, boundary=boundary, fluid=fluid, stresslet=0.3)
    r = _cilium(5, 0.8, seed=4)
    sus = jaxfil.Suspension(fil, 1)
    v = jax.jit(lambda x: sus.velocity_unchecked(x))(r[None])[0]
    np.testing.assert_allclose(v, fil.velocity(r), rtol=0, atol=1e-14)
    np.testing.assert_allclose(
        jax.jit(lambda x: sus.constraint_forces(x))(r[None])[0],
        fil.constraint_force(r),
        rtol=0,
        atol=1e-14,
    )


def test_carpet_pins_every_base_and_moves_by_the_wall_kernels():
    """A 2 x 2 hexagonal carpet of bent cilia: every base is at rest; the velocities are the
    wall kernels applied to the potential forces plus the four pin forces, and the
    stresslets (second route); the pins' forces are coupled (not each filament's own)."""
    fil = jaxfil.ActiveFilament(n_beads=5, boundary="clamped", fluid="wall", stresslet=0.3)
    r = jaxfil.lattice_carpet((2, 2), 5, 9.0, lattice="hexagonal", perturbation=1.0, seed=1)
    assert r.shape == (4, 5, 3) and np.allclose(r[:, 0, 2], 3.0)
    sus = jaxfil.Suspension(fil, 4)
    v, f_c = jax.jit(lambda x: sus._constrained(x))(r)
    assert np.abs(v[:, 0]).max() == 0.0
    f = sus.forces(r).at[:, 0].add(f_c).reshape(-1, 3)
    flat = r.reshape(-1, 3)
    u = wall.velocity_from_forces(flat, f, 1.0, 1 / 6) + wall.velocity_from_stresslets(
        flat, sus.stresslets(r).reshape(-1, 3, 3), 1.0
    )
    u = np.asarray(u).reshape(4, 5, 3)
    assert np.abs(u[:, 0]).max() < 1e-13 * np.abs(u).max()
    np.testing.assert_allclose(v[:, 1:], u[:, 1:], rtol=0, atol=1e-13 * np.abs(u).max())
    alone = np.stack([np.asarray(fil.constraint_force(x)) for x in r])
    assert np.abs(f_c - alone).max() > 1e-4 * np.abs(alone).max()  # the neighbours matter


def test_carpet_velocity_jacobian_is_exact():
    """Three bent cilia 6a apart: the carpet's structured Jacobian (pair tables and images of
    all beads, the image derivatives in closed form from 12 beads on, the joint pin forces'
    response) equals `jax.jacfwd` of its velocity."""
    fil = jaxfil.ActiveFilament(n_beads=4, boundary="clamped", fluid="wall", stresslet=0.3)
    shift = jnp.array([[6.0, 1.0, 0.0]])
    r = jnp.stack([_cilium(4, 0.8, seed=6 + k) + k * shift for k in range(3)])
    assert r.shape[0] * r.shape[1] >= wall._CLOSED_FORM_MIN_BEADS
    sus = jaxfil.Suspension(fil, 3)
    exact = jax.jit(lambda x: jax.jacfwd(sus.velocity_unchecked)(x))(r)
    jac = jax.jit(lambda x: sus.velocity_jacobian(x))(r)
    assert np.abs(exact[0, :, :, 1]).max() > 1e-3 * np.abs(exact).max()  # coupled
    np.testing.assert_allclose(jac, exact, rtol=0, atol=1e-14 * np.abs(exact).max())


def test_carpet_members_decouple_as_the_spacing_grows():
    """Two cilia side by side: the change of each one's velocity by the other falls off at
    least as fast as the wall's slowest far field along it (a force parallel to the wall,
    spacing^-3; here faster, their net forces along the wall being small), and vanishes."""
    fil = jaxfil.ActiveFilament(n_beads=5, boundary="clamped", fluid="wall", stresslet=0.3)
    one = _cilium(5, 0.8, seed=5)
    alone = np.asarray(fil.velocity(one))
    sus = jaxfil.Suspension(fil, 2)
    step = jax.jit(lambda x: sus.velocity_unchecked(x))
    change = []
    for d in (400.0, 800.0):
        pair = jnp.stack([one, one + jnp.array([[0.0, d, 0.0]])])
        change.append(np.abs(np.asarray(step(pair))[0] - alone).max())
    assert change[0] / change[1] > 8.0 * 0.95
    assert change[1] < 1e-7 * np.abs(alone).max()


def test_a_carpet_runs_with_fixed_bases_above_the_wall():
    import diffrax

    fil = jaxfil.ActiveFilament(n_beads=5, boundary="clamped", fluid="wall", stresslet=0.5)
    r0 = jaxfil.lattice_carpet((2, 1), 5, 10.0, perturbation=0.6, seed=2)
    sus = jaxfil.Suspension(fil, 2)
    traj = jaxfil.simulate_suspension(sus, r0, 30.0, n_saves=3, solver=diffrax.Tsit5())
    p = np.asarray(traj.positions)
    np.testing.assert_array_equal(p[:, :, 0], np.broadcast_to(r0[:, 0], p[:, :, 0].shape))
    assert p[..., 2].min() > 1.0 and np.abs(p[-1] - r0).max() > 0.05
    with pytest.raises(ValueError, match="bead 2 of filament 1 is at z = 0.5"):
        jaxfil.simulate_suspension(sus, r0.at[0, 1, 2].set(0.5), 1.0)
    with pytest.raises(ValueError, match="`temperature` must be 0"):
        jaxfil.simulate_suspension(sus, r0, 1.0, temperature=1.0, key=0)
    with pytest.raises(ValueError, match="`lattice` must be"):
        jaxfil.lattice_carpet((2, 2), 5, 9.0, lattice="kagome")


@pytest.mark.parametrize(
    "boundary, clamp",
    [("free", None), ("tethered", None), ("clamped", (0.0, 0.0, 1.0)), ("clamped", (0.5, 0, 1))],
)
def test_limit_cycle_symmetries_at_the_wall_are_the_wall_symmetries(boundary, clamp):
    """The shooting's symmetry rows at the wall (`_generators`) are exactly the rigid motions
    that commute with the flow there: each nonzero one, applied as a finite motion, carries
    velocities with it; each dropped one (translation off the wall, turns about axes in its
    plane, the turn about a tilted clamp's axis) does not, and the rigid motions a relative
    orbit may make (`_rigid_basis`) span the kept turns and shifts."""
    from jaxfil._limit_cycle import _act, _generators, _rigid_basis, _rigid_center

    kw = {} if clamp is None else {"clamp_direction": clamp}
    fil = jaxfil.ActiveFilament(n_beads=6, boundary=boundary, fluid="wall", stresslet=0.2, **kw)
    r = _shape(6, lean=0.8) + jnp.asarray([[0.0, 0.0, 1.0]])
    if boundary == "clamped":
        d = np.asarray(fil.clamp_direction)
        r = r.at[1].set(r[0] + 4.0 * jnp.asarray(d))
    center = _rigid_center(fil, r)
    v = fil.velocity(r)

    def commutes(xi):
        """Whether the finite rigid motion exp(xi) (rotation, then translation) about the
        pivot or centroid carries the velocity field with it."""
        moved = _act(jnp.asarray(xi), r, center)
        rot = _act(jnp.concatenate([jnp.asarray(xi[:3]), jnp.zeros(3)]), v, jnp.zeros(3))
        return float(jnp.max(jnp.abs(fil.velocity(moved) - rot))) < 1e-12 * float(
            jnp.max(jnp.abs(v))
        )

    gens = np.asarray(_generators(fil, r, center))
    kept = np.abs(gens).reshape(len(gens), -1).max(axis=1) > 0
    basis = np.asarray(_rigid_basis(fil))
    candidates = [np.eye(6)[k] * 0.4 for k in range(6)]
    if boundary == "clamped":
        candidates = [0.4 * np.r_[d, 0, 0, 0]]
    allowed = [commutes(xi) for xi in candidates]
    if boundary == "free":
        # generators: shifts x, y, z, then turns about x, y, z; candidates: turns, then shifts
        assert kept.tolist() == [True, True, False, False, False, True]
        assert allowed == [False, False, True, True, True, False]
        np.testing.assert_array_equal(basis, np.eye(6)[:, 2:5])
    elif boundary == "tethered":
        assert kept.tolist()[3:] == [False, False, True]
        assert allowed[:3] == [False, False, True]
        np.testing.assert_array_equal(basis, np.eye(6)[:, 2:3])
    else:
        upright = clamp == (0.0, 0.0, 1.0)
        assert kept.tolist()[3:] == [upright] and allowed == [upright]
    if boundary == "clamped" and not upright:
        with pytest.raises(ValueError, match="clamp_direction"):
            jaxfil.limit_cycle(fil, r, 1e3, relative=True)
