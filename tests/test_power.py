"""The dissipated power: single-sphere constants against volume integrals of the flow fields,
the force term against the energy release rate along a simulated run, and limiting cases."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxfil

A, ETA = 1.3, 0.7


def _volume_dissipation(flow, a, eta, n_r=48, n_theta=24, n_phi=48):
    r"""$2\eta\int_{|x|>a}\mathbf{E}:\mathbf{E}\,dV$ of a flow about the origin: Gauss-Legendre
    in $u = a/r\in(0, 1)$ and in $\cos\theta$, trapezoid in $\phi$ (exponentially accurate for the
    polynomial-in-angle, algebraically decaying single-sphere flows)."""
    u, wu = np.polynomial.legendre.leggauss(n_r)
    u, wu = 0.5 * (u + 1.0), 0.5 * wu
    r, wr = a / u, wu * a / u**2
    c, wc = np.polynomial.legendre.leggauss(n_theta)
    phi = np.arange(n_phi) * 2.0 * np.pi / n_phi
    rr, cc, pp = np.meshgrid(r, c, phi, indexing="ij")
    weights = np.einsum("i,j,k->ijk", wr * r**2, wc, np.full(n_phi, 2.0 * np.pi / n_phi))
    st = np.sqrt(1.0 - cc**2)
    points = np.stack([rr * st * np.cos(pp), rr * st * np.sin(pp), rr * cc], -1).reshape(-1, 3)
    grad = jax.vmap(jax.jacfwd(lambda x: flow(x[None])[0]))(jnp.asarray(points))
    e = 0.5 * (grad + jnp.swapaxes(grad, -1, -2))
    return float(jnp.sum(2.0 * eta * jnp.sum(e**2, axis=(-1, -2)) * weights.reshape(-1)))


def test_single_sphere_dissipation_constants_match_volume_integrals_of_the_flows():
    origin = jnp.zeros((1, 3))
    t = jnp.array([0.3, -0.5, 0.8]) / jnp.linalg.norm(jnp.array([0.3, -0.5, 0.8]))
    s = 0.9 * (jnp.outer(t, t) - jnp.eye(3) / 3.0)
    force = jnp.array([0.2, 1.1, -0.4])
    q = jnp.array([0.5, -0.2, 0.3])
    stresslet = _volume_dissipation(
        lambda p: jaxfil.flow_from_stresslets(p, origin, s[None], A), A, ETA
    )
    forced = _volume_dissipation(
        lambda p: jaxfil.flow_from_forces(p, origin, force[None], A, ETA), A, ETA
    )
    motile = _volume_dissipation(
        lambda p: jaxfil.flow_from_quadrupoles(p, origin, q[None], A), A, ETA
    )
    from jaxfil._observables import SQUIRMER_DISSIPATION, STRESSLET_DISSIPATION

    assert stresslet == pytest.approx(
        STRESSLET_DISSIPATION * np.pi * ETA * A**3 * float(jnp.sum(s**2)), rel=1e-10
    )
    assert STRESSLET_DISSIPATION == pytest.approx(4.0 * 49.0 / 25.0, rel=1e-15)
    # Stokes drag: the work rate of a force on a translating sphere, F.V = F^2 / (6 pi eta a)
    assert forced == pytest.approx(float(force @ force) / (6.0 * np.pi * ETA * A), rel=1e-10)
    assert motile == pytest.approx(SQUIRMER_DISSIPATION * np.pi * ETA * A * float(q @ q), rel=1e-10)


def test_force_term_is_minus_the_energy_release_rate_along_a_simulated_run():
    # an active tethered arc: bending, springs, stresslets and the tether all at work
    fil = jaxfil.ActiveFilament(n_beads=10, stresslet=0.4, boundary="tethered")
    r0 = jaxfil.arc(10, 4.0, radius=14.0)
    h = 0.025  # the fastest (bond) relaxation time is 6 pi eta a / k = pi
    run = jaxfil.simulate(fil, r0, 8 * h, n_saves=9, rtol=1e-12, atol=1e-13)
    energy = np.array([float(fil.energy(p)) for p in np.asarray(run.positions)])
    # one-sided fourth-order differences of U(t) at t = 0, steps h and 2h
    stencil = np.array([-25.0, 48.0, -36.0, 16.0, -3.0]) / 12.0
    release_h = -np.dot(stencil, energy[:5]) / h
    release_2h = -np.dot(stencil, energy[::2]) / (2 * h)
    power = jaxfil.dissipated_power(fil, r0)
    err_h = abs(float(power.forces) - release_h)
    err_2h = abs(float(power.forces) - release_2h)
    assert err_h < 1e-6 * abs(release_h)
    assert err_h < err_2h / 8.0  # the difference converges to it at fourth order
    s0 = 0.4
    assert float(power.active) == pytest.approx(
        392.0 / 75.0 * np.pi * float(fil.viscosity * fil.bead_radius**3) * 10 * s0**2, rel=1e-12
    )
    assert float(power.total) == pytest.approx(float(power.forces) + float(power.active))


def test_passive_power_is_the_positive_quadratic_form_of_the_mobility():
    rng = np.random.default_rng(3)
    r = np.asarray(jaxfil.arc(9, 4.0, radius=10.0)) + 0.3 * rng.normal(size=(9, 3))
    for boundary in ("free", "tethered"):
        fil = jaxfil.ActiveFilament(n_beads=9, stresslet=0.0, boundary=boundary)
        power = jaxfil.dissipated_power(fil, r)
        f = np.array(fil.forces(r))
        # V = mu F_total with the tether's force on the pinned bead included; that force does
        # no work (V_1 = 0), so sum F.V = F_total . mu F_total
        f[0] += np.asarray(fil.constraint_force(r))
        mu = np.asarray(fil.mobility(r))
        assert float(power.forces) == pytest.approx(f.ravel() @ mu @ f.ravel(), rel=1e-10)
        assert float(power.forces) > 0.0
        assert float(power.active) == 0.0
        assert float(power.total) == float(power.forces)


def test_motile_beads_with_local_drag_dissipate_drag_plus_squirming():
    v_s = 0.3
    fil = jaxfil.ActiveFilament(
        n_beads=8, stresslet=0.5, self_propulsion=v_s, hydrodynamics="local"
    )
    r = jaxfil.arc(8, 4.0, radius=9.0)
    f = np.asarray(fil.forces(r))
    drag = 6.0 * np.pi * float(fil.viscosity * fil.bead_radius)
    power = jaxfil.dissipated_power(fil, r)
    # V = F / drag + v_s t: the forces work against drag only; each squirmer adds 12 pi eta a v_s^2
    assert float(power.forces) == pytest.approx(np.sum(f**2) / drag, rel=1e-12)
    assert float(power.active) == pytest.approx(12.0 * np.pi * float(fil.viscosity) * 8 * v_s**2)


def test_power_over_frames_and_bad_velocities():
    fil = jaxfil.ActiveFilament(n_beads=6, stresslet=0.2)
    frames = np.stack([jaxfil.arc(6, 4.0, radius=rad) for rad in (8.0, 12.0, 30.0)])
    power = jaxfil.dissipated_power(fil, frames)
    assert power.total.shape == (3,)
    one = jaxfil.dissipated_power(fil, frames[1])
    assert float(power.forces[1]) == pytest.approx(float(one.forces), rel=1e-12)
    with pytest.raises(ValueError, match="velocities"):
        jaxfil.dissipated_power(fil, frames, np.zeros((3, 5, 3)))
