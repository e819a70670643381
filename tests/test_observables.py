"""Observables on analytic trajectories, and the classifier on synthetic signals and short
simulated runs."""

import numpy as np
import pytest

import jaxfil

N, B0 = 12, 4.0
FREE = jaxfil.ActiveFilament(n_beads=N, stresslet=0.3)
TETHERED = jaxfil.ActiveFilament(n_beads=N, stresslet=0.3, boundary="tethered")


def _rot_z(phi):
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _arc():
    r = np.asarray(jaxfil.arc(N, B0, radius=15.0))
    return r - r.mean(axis=0)


def rigid_translation(t, velocity):
    r0 = _arc()
    pos = r0[None] + t[:, None, None] * velocity[None, None, :]
    return pos, np.broadcast_to(velocity, pos.shape).copy()


def rigid_rotation(t, omega, centre_velocity=(0.0, 0.0, 0.0)):
    """An arc spinning about the z axis through its centre of mass, which moves uniformly."""
    r0 = _arc()
    rot = np.stack([_rot_z(omega * ti) for ti in t])
    rel = np.einsum("tij,nj->tni", rot, r0)
    centre_velocity = np.asarray(centre_velocity)
    pos = rel + t[:, None, None] * centre_velocity
    vel = np.cross(np.array([0.0, 0.0, omega]), rel) + centre_velocity
    return pos, vel


def travelling_wave(t, amplitude=3.0, wavelength=30.0, omega=2 * np.pi / 50.0):
    x = B0 * np.arange(N)
    phase = 2 * np.pi * x[None, :] / wavelength - omega * t[:, None]
    pos = np.zeros((t.size, N, 3))
    pos[..., 0] = x
    pos[..., 1] = amplitude * np.sin(phase)
    vel = np.zeros_like(pos)
    vel[..., 1] = -amplitude * omega * np.cos(phase)
    return pos, vel


T = np.linspace(0.0, 400.0, 401)


def test_centre_of_mass_velocity_and_angular_velocity_of_rigid_motions():
    v = np.array([0.3, -0.1, 0.05])
    pos, vel = rigid_translation(T, v)
    np.testing.assert_allclose(jaxfil.centre_of_mass_velocity(FREE, pos, vel), np.tile(v, (401, 1)))
    np.testing.assert_allclose(jaxfil.angular_velocity(FREE, pos, vel), 0.0, atol=1e-14)
    np.testing.assert_allclose(jaxfil.centre_of_mass(pos[-1]), pos[-1].mean(axis=0))
    pos, vel = rigid_rotation(T, 0.02, centre_velocity=np.array([0.1, 0.0, 0.0]))
    np.testing.assert_allclose(
        jaxfil.angular_velocity(FREE, pos, vel), np.tile([0.0, 0.0, 0.02], (401, 1)), atol=1e-12
    )
    # about the pivot: a filament rotating about bead 1
    rel = pos - pos[:, :1]
    vel_pivot = np.cross(np.array([0.0, 0.0, -0.03]), rel)
    np.testing.assert_allclose(
        jaxfil.angular_velocity(TETHERED, pos, vel_pivot)[:, 2], -0.03, rtol=1e-12
    )


def test_model_velocities_of_a_straight_free_filament_have_no_net_motion():
    r = jaxfil.straight(N, B0)
    np.testing.assert_allclose(jaxfil.centre_of_mass_velocity(FREE, r), 0.0, atol=1e-15)
    np.testing.assert_allclose(jaxfil.angular_velocity(FREE, r), 0.0, atol=1e-15)


def test_curvature_observables_of_an_arc():
    radius = 15.0
    r = np.asarray(jaxfil.arc(N, B0, radius=radius))
    # Eq. (23): mean curvature vector, interior beads have curvature 1/R towards the centre
    p = r[:, :2]  # the arc lies in the xy plane: find the centre of its circle
    c2 = np.linalg.lstsq(2 * (p[1:] - p[0]), np.sum(p[1:] ** 2 - p[0] ** 2, axis=1), rcond=None)[0]
    centre = np.array([*c2, 0.0])
    np.testing.assert_allclose(np.linalg.norm(r - centre, axis=1), radius, rtol=1e-12)
    to_centre = (centre - r[1:-1]) / radius
    expected = -0.3 / (4 * np.pi * float(FREE.viscosity) * B0) * to_centre.sum(0) / radius / N
    np.testing.assert_allclose(jaxfil.curvature_chi(FREE, r), expected, rtol=1e-10, atol=1e-16)
    # Eq. (24): the curvature of a symmetric arc has no moment about the centre of mass
    np.testing.assert_allclose(jaxfil.curvature_omega(FREE, r), 0.0, atol=1e-16)
    np.testing.assert_allclose(jaxfil.local_angular_velocity(FREE, r), 0.0, atol=1e-16)
    local = np.asarray(jaxfil.local_active_velocities(FREE, r))
    np.testing.assert_allclose(local.mean(axis=0), jaxfil.curvature_chi(FREE, r), atol=1e-16)
    # V_CM of the model points the way chi does (the local relation of Fig. 4a)
    v = np.asarray(jaxfil.centre_of_mass_velocity(FREE, r))
    chi = np.asarray(jaxfil.curvature_chi(FREE, r))
    assert np.dot(v, chi) / (np.linalg.norm(v) * np.linalg.norm(chi)) > 0.99
    # tangent angles advance by the bond angle 2 arcsin(b0 / 2R) along the arc
    theta = jaxfil.tangent_angles(r[None])[0]
    np.testing.assert_allclose(np.abs(np.diff(theta)), 2 * np.arcsin(B0 / (2 * radius)))
    kappa = jaxfil.signed_curvature(r[None])[0]
    np.testing.assert_allclose(np.abs(kappa[1:-1]), 1.0 / radius, rtol=1e-12)
    assert np.all(np.sign(kappa[1:-1]) == np.sign(kappa[1]))


def test_planarity_of_planar_and_helical_motion():
    pos, _ = rigid_rotation(T, 0.02)
    assert jaxfil.planarity(pos).max() < 1e-12
    h = np.asarray(jaxfil.helix(N, B0, radius=5.0, pitch=20.0))
    assert jaxfil.planarity(h[None]).max() > 1.0


def test_frequency_and_amplitude_of_a_travelling_wave():
    pos, _ = travelling_wave(T)
    tip = jaxfil.tip_trajectory(pos)[:, 1]
    assert jaxfil.dominant_frequency(T, tip) == pytest.approx(1 / 50.0, rel=1e-3)
    assert jaxfil.beat_amplitude(tip) == pytest.approx(3.0, rel=1e-3)
    with pytest.raises(ValueError, match="uniformly"):
        jaxfil.dominant_frequency(T**2, tip)


@pytest.mark.parametrize(
    "make, boundary, state",
    [
        (
            lambda: (np.broadcast_to(_arc(), (401, N, 3)), np.zeros((401, N, 3))),
            "free",
            "stationary",
        ),
        (lambda: rigid_translation(T, np.array([0.2, 0.1, 0.0])), "free", "translating"),
        (lambda: rigid_rotation(T, 0.02), "free", "rotating"),
        (
            lambda: rigid_rotation(T, 0.02, np.array([0.0, 0.0, 0.1])),
            "free",
            "translating and rotating",
        ),
        (lambda: travelling_wave(T), "tethered", "oscillating"),
    ],
    ids=["stationary", "translating", "rotating", "translating-rotating", "travelling-wave"],
)
def test_classifier_labels_synthetic_motions(make, boundary, state):
    pos, vel = make()
    c = jaxfil.classify(T, pos, vel, boundary=boundary)
    assert c.state == state, c
    if state == "oscillating":
        assert c.period == pytest.approx(50.0, rel=1e-2)
        assert c.recurrence < 1e-3
    else:
        assert np.isnan(c.period)
    assert state in c.summary()


def test_classifier_calls_irregular_deformation_aperiodic():
    rng = np.random.default_rng(0)
    x = B0 * np.arange(N)
    # a shape driven by a random walk in its bending-mode amplitudes: it never recurs
    modes = np.cumsum(rng.standard_normal((T.size, 4)), axis=0)
    basis = np.stack([np.sin((k + 1) * np.pi * x / x[-1]) for k in range(4)])
    pos = np.zeros((T.size, N, 3))
    pos[..., 0] = x
    pos[..., 1] = 0.2 * modes @ basis
    vel = np.gradient(pos, T, axis=0)
    c = jaxfil.classify(T, pos, vel, boundary="tethered")
    assert c.state == "aperiodic", c
    assert c.recurrence > 0.05


def test_classifier_rejects_bad_input():
    pos, vel = rigid_rotation(T, 0.02)
    with pytest.raises(ValueError, match="window"):
        jaxfil.classify(T, pos, vel, window=0.0)
    with pytest.raises(ValueError, match="boundary"):
        jaxfil.classify(T, pos, vel, boundary="pinned")
    with pytest.raises(ValueError, match="rigid_tol"):
        jaxfil.classify(T, pos, vel, rigid_tol=2.0)
    with pytest.raises(ValueError, match=r"\(T, N, 3\)"):
        jaxfil.classify(T, pos, vel[:, :-1])


def test_simulated_runs_are_classified_and_recorded(tmp_path):
    """A tethered filament above threshold rotates rigidly about its pivot (paper Fig. 3g);
    the same filament without activity relaxes from an arc and comes to rest."""
    import json

    import h5py

    from jaxfil._run import run

    config = {
        "filament": {"n_beads": 16, "boundary": "tethered"},
        "activity": {"activity_number": 200.0},
        "run": {"t_final": 4e5, "n_saves": 101, "chunks": 1},
        "output": {"picture": False, "movie": False},
    }
    path, _ = run(config, tmp_path / "tethered.h5")
    with h5py.File(path) as f:
        state, record = f.attrs["state"], json.loads(f.attrs["classification"])
        t, pos = f["t"][...], f["positions"][...]
    assert state == "rotating", record
    assert record["angular_speed"] > 0 and record["deformation"] < 0.02
    assert record["planarity"] < 1e-6  # planar rotation, plane set by the initial condition
    # the rotation rate agrees with the tip's angular speed about the pivot
    _, _, e1, e2 = jaxfil.best_fit_plane(pos)  # the plane of the motion
    tip = pos[:, -1] - pos[:, 0]
    phi = np.unwrap(np.arctan2(tip @ e2, tip @ e1))
    half = t.size // 2
    rate = abs(np.polyfit(t[half:], phi[half:], 1)[0])
    assert rate == pytest.approx(record["angular_speed"], rel=1e-3)
    # the local relation (Fig. 4c): the rotation of the nearest-neighbour active velocity field
    # points along Omega, and is about half of it (the paper's "two times smaller" prefactor)
    fil = jaxfil.ActiveFilament.from_activity_number(200.0, n_beads=16, boundary="tethered")
    omega = np.asarray(jaxfil.angular_velocity(fil, pos[-1]))
    local = np.asarray(jaxfil.local_angular_velocity(fil, pos[-1]))
    assert np.dot(omega, local) / (np.linalg.norm(omega) * np.linalg.norm(local)) > 0.999
    assert 1.5 < np.linalg.norm(omega) / np.linalg.norm(local) < 2.5
    # energy balance of the steady rotation: the shape is steady, so the forces do no net work
    # (-dU/dt = 0) and the filament dissipates only its stresslets' one-body power
    s0 = float(fil.stresslet)
    active = 392.0 / 75.0 * np.pi * float(fil.viscosity * fil.bead_radius**3) * 16 * s0**2
    assert record["active_power"] == pytest.approx(active, rel=1e-12)
    assert abs(record["mean_power_forces"]) < 1e-4 * active
    assert record["mean_power"] == pytest.approx(active, rel=1e-4)

    passive = jaxfil.ActiveFilament(n_beads=16, boundary="tethered", stresslet=0.0)
    traj = jaxfil.simulate(passive, jaxfil.arc(16, 4.0, radius=40.0), 4e5, n_saves=101)
    assert jaxfil.classify_run(passive, traj.t, traj.positions).state == "stationary"


def test_bending_modes_recover_the_cosine_amplitudes_of_a_shape():
    n, b = 20, 4.0
    m = n - 1
    s = (np.arange(m) + 0.5) / m
    amps = np.array([0.0, 0.7, -0.2, 0.0, 0.05])  # mostly the S-shaped second mode
    theta = 0.4 + sum(a * np.cos((k + 1) * np.pi * s) for k, a in enumerate(amps))
    bond = b * np.stack([np.cos(theta), np.sin(theta), np.zeros(m)], axis=-1)
    planar = np.concatenate([np.zeros((1, 3)), np.cumsum(bond, axis=0)])
    q, _ = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))
    rot = q * np.sign(np.linalg.det(q))  # a proper rotation
    pos = planar @ rot.T + np.array([5.0, -3.0, 2.0])
    plane = (rot[:, 0], rot[:, 1])  # the shape's own x and y axes
    got = jaxfil.bending_modes(pos, n_modes=5, plane=plane)
    np.testing.assert_allclose(got, amps, atol=1e-12)
    # in the best-fit plane the sense of the angle is a convention: magnitudes agree
    frames = np.stack([pos, pos])
    np.testing.assert_allclose(
        np.abs(jaxfil.bending_modes(frames, n_modes=5)), np.abs([amps] * 2), atol=1e-12
    )
    # all N - 2 modes reconstruct the angles exactly
    full = jaxfil.bending_modes(pos, n_modes=m - 1, plane=plane)
    k = np.arange(1, m)
    rebuilt = 0.4 + np.cos(np.pi * np.outer(s, k)) @ full
    np.testing.assert_allclose(rebuilt, theta, atol=1e-12)
    for bad in (0, m, 2.5):
        with pytest.raises(ValueError, match="n_modes"):
            jaxfil.bending_modes(pos, n_modes=bad)
