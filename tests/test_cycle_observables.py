"""Observables of periodic orbits (`jaxfil.cycle_observables`) on prescribed waveforms.

The orbits here are built by hand (a travelling bending wave of known amplitude, wave number
and period), so every waveform quantity has an exact value; the time averages are checked
against the per-frame observables they average, and the frame-independence against rigid
motions of the same orbit. The derivatives through `limit_cycle` are checked on the
Stuart-Landau orbit in `test_limit_cycle.py`, and against central differences of converged
beats in `experiments/cycle_gradients.py`.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxfil

N, K, B = 16, 32, 4.0
AMPLITUDE, PERIOD = 0.3, 5.0e4
WAVE_NUMBER = 1.5 * np.pi / ((N - 1) * B)  # three quarters of a wave along the filament


def _wave_orbit(rotation=None, shift=None, amplitude=AMPLITUDE):
    """A tethered filament whose bond j has the tangent angle A cos(k s_j - 2 pi t / T) at the
    phases t_k = kT/K (s_j = (j + 1/2) b): a bending wave running from base to tip."""
    s = (np.arange(N - 1) + 0.5) * B
    t = np.arange(K) / K * PERIOD
    psi = amplitude * np.cos(WAVE_NUMBER * s[None, :] - 2 * np.pi * t[:, None] / PERIOD)
    bonds = B * np.stack([np.cos(psi), np.sin(psi), np.zeros_like(psi)], axis=-1)
    orbit = np.concatenate([np.zeros((K, 1, 3)), np.cumsum(bonds, axis=1)], axis=1)
    rotation = np.eye(3) if rotation is None else rotation
    shift = np.zeros(3) if shift is None else shift
    return orbit @ rotation.T + shift, psi


def _cycle(orbit, rigid_motion=None, rigid_center=None):
    zero = jnp.zeros(())
    return jaxfil.LimitCycle(
        positions=jnp.asarray(orbit[0]),
        period=jnp.asarray(PERIOD),
        orbit=jnp.asarray(orbit),
        rigid_motion=jnp.zeros(6) if rigid_motion is None else jnp.asarray(rigid_motion),
        rigid_center=jnp.zeros(3) if rigid_center is None else jnp.asarray(rigid_center),
        multipliers=jnp.zeros((0,), jnp.complex128),
        floquet_vectors=jnp.zeros((0, N, 3), jnp.complex128),
        multiplier_errors=jnp.zeros((0,)),
        residual=zero,
        iterations=jnp.asarray(1),
        monodromy_evaluations=jnp.asarray(1),
        status=jnp.asarray(0),
    )


@pytest.fixture(scope="module")
def filament():
    return jaxfil.ActiveFilament.from_activity_number(200.0, n_beads=N, boundary="tethered")


def test_the_waveform_of_a_travelling_wave_has_its_amplitude_wave_number_and_speed(filament):
    orbit, psi = _wave_orbit()
    obs = jaxfil.cycle_observables(filament, _cycle(orbit), n_harmonics=3)
    assert obs.tangent_angle.shape == (K, N - 1) and obs.harmonics.shape == (3, N - 1)
    # the body frame turns the angles by a constant (the mean axis), and may reflect them
    centred = np.asarray(obs.tangent_angle) - np.asarray(obs.mean_tangent_angle)
    sign = np.sign(centred[0, 0] * psi[0, 0])
    np.testing.assert_allclose(sign * centred, psi - psi.mean(axis=0), atol=1e-12)
    np.testing.assert_allclose(np.abs(obs.harmonics[0]), AMPLITUDE, rtol=1e-12)
    np.testing.assert_allclose(np.abs(obs.harmonics[1:]), 0.0, atol=1e-12)
    np.testing.assert_allclose(obs.wave_number, WAVE_NUMBER, rtol=1e-12)
    np.testing.assert_allclose(obs.frequency, 2 * np.pi / PERIOD, rtol=1e-15)
    np.testing.assert_allclose(obs.wave_speed, 2 * np.pi / PERIOD / WAVE_NUMBER, rtol=1e-12)
    tip = orbit[:, -1]
    rms = np.sqrt(np.mean(np.sum((tip - tip.mean(axis=0)) ** 2, axis=-1)))
    np.testing.assert_allclose(obs.amplitude, np.sqrt(2) * rms, rtol=1e-12)
    assert float(obs.amplitude) > 0.1 * AMPLITUDE * (N - 1) * B  # the tip moves
    # the body axis points from the pivot to the tip side
    assert float(obs.body_frame[0] @ (orbit[:, -1] - orbit[:, 0]).mean(axis=0)) > 0
    # the same wave running the other way (time reversed) has the opposite wave number
    backward = np.concatenate([orbit[:1], orbit[1:][::-1]])
    obs_back = jaxfil.cycle_observables(filament, _cycle(backward))
    np.testing.assert_allclose(obs_back.wave_number, -WAVE_NUMBER, rtol=1e-12)


def test_the_body_axis_is_the_mean_end_to_end_vector_also_for_a_beat_wider_than_long(filament):
    """A wave of angle amplitude 1.8 rad sweeps wider than it is long: the gyration tensor's
    principal axis is lateral. The body axis stays the mean end-to-end vector, along which the
    filament pumps; the principal axis, where the two in-plane eigenvalues cross, would turn
    by 90 degrees to the direction in which the mean force vanishes by symmetry."""
    rotation = np.linalg.qr(np.random.default_rng(5).normal(size=(3, 3)))[0]
    rotation *= np.linalg.det(rotation)
    for amplitude, lateral in ((0.3, False), (1.8, True)):
        orbit, _ = _wave_orbit(rotation, np.array([1.0, 2.0, -3.0]), amplitude=amplitude)
        rel = (orbit - orbit[:, :1]).reshape(-1, 3)
        principal = np.linalg.eigh(rel.T @ rel)[1][:, 2]
        assert (abs(principal @ rotation[:, 1]) > 0.99) == lateral  # the case being tested
        obs = jaxfil.cycle_observables(filament, _cycle(orbit))
        axis = np.mean(orbit[:, -1] - orbit[:, 0], axis=0)
        np.testing.assert_allclose(obs.body_frame[0], axis / np.linalg.norm(axis), atol=1e-12)
        np.testing.assert_allclose(obs.body_frame[0], rotation[:, 0], atol=1e-12)
        np.testing.assert_allclose(obs.body_frame @ obs.body_frame.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(np.abs(obs.body_frame[2] @ rotation[:, 2]), 1.0, rtol=1e-12)
        np.testing.assert_allclose(obs.thrust, obs.fluid_force @ rotation[:, 0], rtol=1e-12)
        lateral_force = obs.fluid_force @ rotation[:, 1]
        assert abs(float(obs.thrust)) > 100 * abs(float(lateral_force))  # pumps along e1


def test_cycle_averages_are_the_means_of_the_frame_observables_and_do_not_see_rigid_motions(
    filament,
):
    orbit, _ = _wave_orbit()
    obs = jaxfil.cycle_observables(filament, _cycle(orbit))
    power = jaxfil.dissipated_power(filament, jnp.asarray(orbit))
    np.testing.assert_allclose(obs.power, np.mean(power.total), rtol=1e-12)
    np.testing.assert_allclose(obs.elastic_power, np.mean(power.forces), rtol=1e-12)
    pumped = [np.sum(filament.forces(r), axis=0) + filament.constraint_force(r) for r in orbit]
    np.testing.assert_allclose(obs.fluid_force, np.mean(pumped, axis=0), rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(obs.thrust, obs.fluid_force @ obs.body_frame[0], rtol=1e-12)
    np.testing.assert_allclose(obs.velocity, 0.0, atol=1e-16)  # a periodic orbit
    turning = np.mean(jaxfil.angular_velocity(filament, jnp.asarray(orbit)), axis=0)
    np.testing.assert_allclose(obs.angular_velocity, turning, rtol=1e-12)
    assert abs(float(obs.thrust)) > 0.01  # the wave pumps along the filament

    # the same orbit turned and moved: scalars and the waveform unchanged, vectors turned
    rotation = np.linalg.qr(np.random.default_rng(3).normal(size=(3, 3)))[0]
    rotation *= np.linalg.det(rotation)
    moved_orbit, _ = _wave_orbit(rotation, np.array([5.0, -2.0, 7.0]))
    moved = jaxfil.cycle_observables(filament, _cycle(moved_orbit))
    for name in ("amplitude", "power", "thrust", "wave_number", "wave_speed"):
        np.testing.assert_allclose(getattr(moved, name), getattr(obs, name), rtol=1e-9)
    np.testing.assert_allclose(moved.tangent_angle, obs.tangent_angle, atol=1e-10)
    np.testing.assert_allclose(moved.fluid_force, rotation @ obs.fluid_force, atol=1e-12)
    np.testing.assert_allclose(moved.body_frame, obs.body_frame @ rotation.T, atol=1e-10)


def test_a_relative_orbit_is_seen_from_the_frame_that_moves_with_its_rigid_motion(filament):
    """The wave carried along by a screw motion exp((t / T) xi) per period (as a free swimmer's
    beat is): the waveform is that of the wave itself, and the velocity is the displacement of
    the centroid over one period divided by T."""
    from jaxfil._limit_cycle import _act

    orbit, _ = _wave_orbit()
    xi = jnp.array([0.02, -0.01, 0.3, 1.5, 0.5, -0.2])
    center = jnp.array([1.0, 2.0, 0.5])
    phases = jnp.arange(K) / K
    carried = jax.vmap(lambda y, s: _act(xi, y, center, s))(jnp.asarray(orbit), phases)
    still = jaxfil.cycle_observables(filament, _cycle(orbit), n_harmonics=2)
    moving = jaxfil.cycle_observables(filament, _cycle(carried, xi, center), n_harmonics=2)
    np.testing.assert_allclose(moving.tangent_angle, still.tangent_angle, atol=1e-10)
    np.testing.assert_allclose(moving.harmonics, still.harmonics, atol=1e-10)
    np.testing.assert_allclose(moving.amplitude, still.amplitude, rtol=1e-10)
    np.testing.assert_allclose(moving.power, still.power, rtol=1e-10)
    start = np.mean(orbit[0], axis=0)
    end = np.mean(np.asarray(_act(xi, jnp.asarray(orbit[0]), center)), axis=0)
    np.testing.assert_allclose(moving.velocity, (end - start) / PERIOD, rtol=1e-12)


def test_cycle_observables_are_differentiable_in_the_parameters_and_check_their_input(filament):
    """At a fixed orbit (no limit cycle here), the parameters enter through the forces and
    the velocities: the gradient of the mean power with respect to a stresslet profile matches
    central differences."""
    orbit, _ = _wave_orbit()
    cycle = _cycle(orbit)
    s0 = filament.stresslet * jnp.linspace(0.8, 1.2, N)

    def power(s):
        fil = jaxfil.with_parameters(filament, stresslet=s)
        return jaxfil.cycle_observables(fil, cycle).power

    grad = jax.grad(power)(s0)
    for n in (0, 7, N - 1):
        h = 1e-6 * float(s0[n])
        fd = (power(s0.at[n].add(h)) - power(s0.at[n].add(-h))) / (2 * h)
        np.testing.assert_allclose(grad[n], fd, rtol=1e-6)

    with pytest.raises(ValueError, match="`n_harmonics` must be in \\[1, 15\\]"):
        jaxfil.cycle_observables(filament, cycle, n_harmonics=16)
    with pytest.raises(ValueError, match="`filament` has 12"):
        jaxfil.cycle_observables(jaxfil.ActiveFilament(n_beads=12), cycle)
    with pytest.raises(ValueError, match="`cycle` must be a `LimitCycle`"):
        jaxfil.cycle_observables(filament, orbit)
