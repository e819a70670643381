"""Periodic orbits by Newton shooting; their parameter derivatives by implicit differentiation."""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxfil


class StuartLandau(eqx.Module):
    r"""$\dot z = (\mu + i\omega)z - (1 + i\gamma)|z|^2 z$, $\dot w = -\lambda w$: a limit cycle of
    radius $\sqrt\mu$, period $2\pi/(\omega - \gamma\mu)$ and multipliers $1$, $e^{-2\mu T}$,
    $e^{-\lambda T}$, all in closed form."""

    mu: jax.Array
    omega: jax.Array
    gamma: jax.Array
    lam: jax.Array

    def __call__(self, y):
        x, v, w = y
        r2 = x * x + v * v
        dx = self.mu * x - self.omega * v - r2 * (x - self.gamma * v)
        dv = self.omega * x + self.mu * v - r2 * (v + self.gamma * x)
        return jnp.stack([dx, dv, -self.lam * w])


def _system(mu=0.5, omega=2.0, gamma=0.8, lam=0.3):
    return StuartLandau(*(jnp.asarray(v, jnp.float64) for v in (mu, omega, gamma, lam)))


def test_limit_cycle_of_the_stuart_landau_oscillator_has_its_closed_form_period_and_multipliers():
    sys = _system()
    mu, omega, gamma, lam = 0.5, 2.0, 0.8, 0.3
    period = 2 * np.pi / (omega - gamma * mu)
    cycle = jaxfil.limit_cycle(sys, jnp.array([0.75, 0.1, 0.05]), 1.1 * period, tol=1e-9)
    np.testing.assert_allclose(cycle.period, period, rtol=1e-7)
    np.testing.assert_allclose(jnp.sum(cycle.positions[:2] ** 2), mu, rtol=1e-7)
    np.testing.assert_allclose(cycle.positions[2], 0.0, atol=1e-8)
    expected = np.sort([1.0, np.exp(-2 * mu * period), np.exp(-lam * period)])[::-1]
    np.testing.assert_allclose(np.abs(cycle.multipliers), expected, rtol=1e-5, atol=1e-9)
    assert bool(cycle.stable)
    np.testing.assert_allclose(cycle.frequency, omega - gamma * mu, rtol=1e-7)
    # with the transverse coordinate growing (lambda < 0) the same orbit is a saddle: Newton
    # converges on it all the same, and it is reported unstable
    saddle = jaxfil.limit_cycle(
        _system(lam=-lam), jnp.array([0.75, 0.1, 0.05]), 1.1 * period, tol=1e-9
    )
    np.testing.assert_allclose(saddle.period, period, rtol=1e-7)
    np.testing.assert_allclose(np.abs(saddle.multipliers[0]), np.exp(lam * period), rtol=1e-5)
    assert not bool(saddle.stable)


@pytest.mark.parametrize("derivative", ["replay", "variational"])
def test_period_and_orbit_derivatives_match_the_closed_form(derivative):
    """Both routes to the parameter derivative: the recorded solve replayed (its transpose in
    reverse mode), and the forced variational equation (one solve with a tangent per
    parameter)."""
    guess = jnp.array([0.7, 0.0, 0.1])

    def observables(sys):
        cycle = jaxfil.limit_cycle(sys, guess, 4.0, tol=1e-10, n_phases=8, derivative=derivative)
        return (cycle.period, jnp.sum(cycle.positions[:2] ** 2), cycle.orbit), cycle

    sys = _system()
    (d_period, d_radius2, d_orbit), cycle = jax.jacrev(observables, has_aux=True)(sys)
    mu, omega, gamma = 0.5, 2.0, 0.8
    freq = omega - gamma * mu
    # the orbit on its phase grid: z(t_k) = sqrt(mu) exp(i (theta_0 + 2 pi k / K)), the phase
    # condition fixing theta_0; so dz_k/dmu = z_k / (2 mu) and nothing else moves it (a missing
    # dT term in the sample times t_k = kT/K would turn the later phases)
    angles = np.arctan2(cycle.positions[1], cycle.positions[0]) + 2 * np.pi * np.arange(8) / 8
    expected = np.stack([np.cos(angles), np.sin(angles), 0 * angles], 1) * np.sqrt(mu)
    np.testing.assert_allclose(cycle.orbit, expected, atol=1e-8)
    np.testing.assert_allclose(d_orbit.mu, expected / (2 * mu), atol=1e-6)
    for name in ("omega", "gamma", "lam"):
        np.testing.assert_allclose(getattr(d_orbit, name), 0.0, atol=1e-6)
    np.testing.assert_allclose(d_period.mu, 2 * np.pi * gamma / freq**2, rtol=1e-6)
    np.testing.assert_allclose(d_period.omega, -2 * np.pi / freq**2, rtol=1e-6)
    np.testing.assert_allclose(d_period.gamma, 2 * np.pi * mu / freq**2, rtol=1e-6)
    np.testing.assert_allclose(d_period.lam, 0.0, atol=1e-8)
    # the orbit radius: r^2 = mu whatever the phase the Newton solve settled on
    np.testing.assert_allclose(d_radius2.mu, 1.0, rtol=1e-6)
    np.testing.assert_allclose(d_radius2.omega, 0.0, atol=1e-7)
    # forward mode gives the same
    _, (tangent, _, tangent_orbit) = jax.jvp(
        lambda m: observables(eqx.tree_at(lambda s: s.mu, sys, m))[0], (sys.mu,), (1.0,)
    )
    np.testing.assert_allclose(tangent, d_period.mu, rtol=1e-8)
    np.testing.assert_allclose(tangent_orbit, d_orbit.mu, atol=1e-10)


def test_limit_cycle_reports_a_failed_newton_solve_and_bad_arguments():
    sys = _system()
    with pytest.raises(RuntimeError, match="did not converge: residual"):
        jaxfil.limit_cycle(sys, jnp.array([3.0, 0.0, 1.0]), 1.0, max_iterations=1)
    with pytest.raises(ValueError, match="`period_guess`"):
        jaxfil.limit_cycle(sys, jnp.array([1.0, 0.0, 0.0]), -1.0)
    with pytest.raises(ValueError, match="`max_iterations`"):
        jaxfil.limit_cycle(sys, jnp.array([1.0, 0.0, 0.0]), 1.0, max_iterations=0)
    with pytest.raises(ValueError, match="`max_recorded_steps`"):
        jaxfil.limit_cycle(sys, jnp.array([1.0, 0.0, 0.0]), 1.0, max_recorded_steps=0)
    with pytest.raises(ValueError, match="`derivative` must be one of"):
        jaxfil.limit_cycle(sys, jnp.array([1.0, 0.0, 0.0]), 1.0, derivative="adjoint")
    with pytest.raises(ValueError, match="needs `solver` None or a jaxfil.Rodas5P"):
        jaxfil.limit_cycle(
            sys, jnp.array([1.0, 0.0, 0.0]), 1.0, derivative="variational", solver=diffrax.Tsit5()
        )
    # the derivative's recorded solve needs more steps than it may keep: an error naming the
    # argument, not a truncated derivative
    with pytest.raises(Exception, match="max_recorded_steps"):
        jax.grad(
            lambda s: (
                jaxfil.limit_cycle(
                    s, jnp.array([0.7, 0.0, 0.1]), 4.0, max_recorded_steps=3, derivative="replay"
                ).period
            )
        )(sys)
    fil = jaxfil.ActiveFilament(n_beads=5, boundary="tethered")
    with pytest.raises(ValueError, match="positions"):
        jaxfil.limit_cycle(fil, jnp.zeros((4, 3)), 1.0)


class TwoOscillators(eqx.Module):
    r"""Two uncoupled Stuart-Landau oscillators of unit radius, frequencies 1 and `ratio`: for an
    irrational `ratio` every state on the torus is quasi-periodic, and no orbit is periodic."""

    ratio: jax.Array

    def __call__(self, y):
        out = []
        for (x, v), w in ((y[:2], 1.0), (y[2:], self.ratio)):
            r2 = x * x + v * v
            out += [(1 - r2) * x - w * v, (1 - r2) * v + w * x]
        return jnp.stack(out)


@pytest.mark.parametrize("method", ["dense", "krylov"])
def test_newton_stops_early_and_says_so_on_a_quasi_periodic_state(method):
    """On a torus with incommensurate frequencies there is no periodic orbit: Newton's residual
    cannot fall (the least-squares step leaves the torus directions alone), and the solve stops
    after three passes without progress, naming the likely cause, rather than running its
    `max_iterations` solves."""
    sys = TwoOscillators(jnp.asarray(np.sqrt(2.0)))
    y0 = jnp.array([1.0, 0.0, 1.0, 0.0])
    kw = dict(method=method, max_iterations=30, period_window=None, throw=False)
    cycle = jaxfil.limit_cycle(sys, y0, 2 * np.pi, krylov_block=2, **kw)
    assert int(cycle.status) == 1 and 3 <= int(cycle.iterations) < 30
    assert float(cycle.residual) > 0.1
    with pytest.raises(RuntimeError, match="no periodic orbit near the guess"):
        jaxfil.limit_cycle(sys, y0, 2 * np.pi, krylov_block=2, **{**kw, "throw": True})
    # commensurate (ratio 2): the same start is on a periodic orbit of period 2 pi, found
    cycle = jaxfil.limit_cycle(TwoOscillators(jnp.asarray(2.0)), y0, 2 * np.pi * 1.01, **kw)
    assert int(cycle.status) == 0
    np.testing.assert_allclose(cycle.period, 2 * np.pi, rtol=1e-6)


class StuartLandauWithTail(eqx.Module):
    """The Stuart-Landau cycle (mu = 1/2, omega = 2, gamma = 0.8) driving a chain of decaying
    coordinates `w` (rates `lam`, coupled to their neighbours through the oscillator): a
    monodromy matrix with a spread of multipliers, most of them small, like a filament's."""

    lam: jax.Array

    def __call__(self, y):
        x, v, w = y[0], y[1], y[2:]
        r2 = x * x + v * v
        dx = 0.5 * x - 2.0 * v - r2 * (x - 0.8 * v)
        dv = 2.0 * x + 0.5 * v - r2 * (v + 0.8 * x)
        dw = -self.lam * w + 0.1 * x * jnp.roll(w, 1)
        return jnp.concatenate([jnp.stack([dx, dv]), dw])


def test_newton_picard_route_finds_the_orbit_and_the_leading_multipliers_of_the_dense_route():
    sys = StuartLandauWithTail(jnp.linspace(0.05, 3.0, 20))
    period = 2 * np.pi / (2.0 - 0.8 * 0.5)
    guess = jnp.concatenate([jnp.array([0.75, 0.1]), 0.05 * jnp.ones(20)])
    dense = jaxfil.limit_cycle(sys, guess, 1.05 * period, method="dense", tol=1e-9)
    krylov = jaxfil.limit_cycle(
        sys, guess, 1.05 * period, method="krylov", tol=1e-9, krylov_block=4, krylov_dim=16
    )
    for cycle in (dense, krylov):
        assert int(cycle.status) == 0 and bool(cycle.converged)
        np.testing.assert_allclose(cycle.period, period, rtol=1e-8)
        np.testing.assert_allclose(jnp.sum(cycle.positions[:2] ** 2), 0.5, rtol=1e-7)
    # the tangent solves of the Krylov route: a few blocks, against one per Newton iteration
    assert int(krylov.monodromy_evaluations) < 3 * int(krylov.iterations)
    assert krylov.multipliers.shape == (12,) and krylov.floquet_vectors.shape == (12, 22)
    # each Ritz value that the route reports converged is an exact multiplier to within its
    # stated residual, and the leading ones (those well above `picard_tol`) are all found
    errors = np.asarray(krylov.multiplier_errors)
    good = errors < 3e-3
    exact = np.abs(np.asarray(dense.multipliers))
    found = np.abs(np.asarray(krylov.multipliers))[good]
    assert good[:4].all()
    distance = np.min(np.abs(found[:, None] - exact[None, :]), axis=1)
    assert np.all(distance <= 2 * errors[good] + 1e-7), (distance, errors[good])
    leading = exact[exact > 0.2]
    assert np.min(np.abs(leading[:, None] - found[None, :]), axis=1).max() < 1e-5
    assert bool(dense.stable) and bool(krylov.stable)


def test_a_stationary_state_and_a_doubled_period_are_reported_not_returned_as_orbits():
    sys = _system()
    period = 2 * np.pi / (2.0 - 0.8 * 0.5)
    guess = jnp.array([0.7, 0.05, 0.1])
    doubled = jaxfil.limit_cycle(sys, guess, 2.02 * period, tol=1e-9, throw=False)
    assert int(doubled.status) == 3 and not bool(doubled.converged)
    np.testing.assert_allclose(doubled.period, 2 * period, rtol=1e-7)
    with pytest.raises(RuntimeError, match="multiple of the orbit's"):
        jaxfil.limit_cycle(sys, guess, 2.02 * period, tol=1e-9)
    # a filament at rest (no activity) is a fixed point: every period "closes"
    fil = jaxfil.ActiveFilament(n_beads=5, stresslet=0.0, boundary="tethered")
    rest = jaxfil.straight(5)
    cycle = jaxfil.limit_cycle(fil, rest, 100.0, method="krylov", throw=False)
    assert int(cycle.status) == 2
    with pytest.raises(RuntimeError, match="stationary"):
        jaxfil.limit_cycle(fil, rest, 100.0, method="krylov")
    with pytest.raises(ValueError, match="`method`"):
        jaxfil.limit_cycle(sys, guess, 1.0, method="gmres")
    with pytest.raises(ValueError, match="`picard_tol`"):
        jaxfil.limit_cycle(sys, guess, 1.0, picard_tol=1.5)


@pytest.mark.parametrize("boundary", ["free", "clamped"])
def test_the_phase_directions_are_symmetries_whose_images_under_the_flow_are_exact(boundary):
    """M g(x) = g(phi_t(x)) for every symmetry generator and M V(x) = V(phi_t(x)): what the
    Newton-Picard route relies on to take these directions' images without tangent solves; and
    the derivative of the flow with respect to its end time is the velocity there."""
    from jaxfil._integrate import default_solver
    from jaxfil._limit_cycle import _flow, _generators

    fil = jaxfil.ActiveFilament.from_activity_number(400.0, n_beads=6, boundary=boundary)
    x = jaxfil.straight(6, perturbation=0.3, seed=1)
    t = 3000.0

    def flow(y, time):
        return _flow(fil, y, time, 1e-9, 1e-11, 10**5, default_solver())[-1]

    gens = _generators(fil, x)
    assert gens.shape[0] == {"free": 6, "tethered": 6, "clamped": 4}[boundary]
    # one solve carries every tangent: the generators, the velocity, and the end time
    d_x = jnp.concatenate([gens, fil.velocity(x)[None], jnp.zeros_like(x)[None]])
    d_t = jnp.zeros(len(d_x)).at[-1].set(1.0)
    end, images = jax.vmap(lambda a, b: jax.jvp(flow, (x, t), (a, b)), (0, 0), (None, 0))(d_x, d_t)
    assert float(jnp.max(jnp.abs(end - x))) > 1e-2  # the state moves
    # (a free filament's rotations about one fixed point: the centroid of x)
    for image, g, g_end in zip(
        images, gens, _generators(fil, end, jnp.mean(x, axis=0)), strict=False
    ):
        np.testing.assert_allclose(image, g_end, atol=1e-7 * float(jnp.max(jnp.abs(g))))
    v_end = fil.velocity(end)
    scale = float(jnp.max(jnp.abs(v_end)))
    np.testing.assert_allclose(images[-2], v_end, atol=1e-4 * scale)  # to the solve tolerance
    np.testing.assert_allclose(images[-1], v_end, atol=1e-5 * scale)


def test_cycle_cli_reads_a_run_reports_the_status_and_stores_the_result(tmp_path, capsys):
    """`jaxfil cycle` on a saved run: a filament at rest has no orbit (status 2, exit 1), the
    result is written to the file; no period to start from and bad frames are input errors."""
    import json

    import h5py

    from jaxfil._cli import main
    from jaxfil._io import config_to_toml, resolve_config

    config = resolve_config(
        {"filament": {"n_beads": 5, "boundary": "tethered"}, "activity": {"stresslet": 0.0}}
    )
    path = tmp_path / "run.h5"
    frames = np.stack([np.asarray(jaxfil.straight(5))] * 2)
    with h5py.File(path, "w") as f:
        f["t"], f["positions"] = np.array([0.0, 1.0]), frames
        f.attrs["config"] = config_to_toml(config)
    assert main(["cycle", str(path)]) == 2
    assert "with no period; give one with --period" in capsys.readouterr().err
    assert main(["cycle", str(path), "--frame", "7", "--period", "50"]) == 2
    assert "--frame must be in [-2, 1]" in capsys.readouterr().err
    assert main(["cycle", str(path), "--period", "50", "--json"]) == 1
    out = capsys.readouterr().out
    assert "limit_cycle (dense): pass 1: residual 0.000e+00" in out  # one line per pass
    assert "stationary state: no periodic orbit" in out
    result = json.loads(out.strip().splitlines()[-1])
    assert result["status"] == 2 and result["method"] == "dense"
    with h5py.File(path, "r") as f:
        assert json.loads(f.attrs["limit_cycle"]) == result
        assert f["limit_cycle/positions"].shape == (5, 3)
        assert f["limit_cycle/multipliers"].shape == (15, 2)


def test_rigid_motions_compose_as_a_one_parameter_group_and_invert_by_the_log():
    from jaxfil._limit_cycle import _act, _exp_rigid, _log_rigid

    rng = np.random.default_rng(0)
    x = jnp.asarray(rng.normal(size=(7, 3)))
    center = jnp.asarray(rng.normal(size=3))
    for xi in (jnp.asarray(rng.normal(size=6)), jnp.asarray(1e-5 * rng.normal(size=6))):
        rotation, shift = _exp_rigid(xi)
        np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-14)
        np.testing.assert_allclose(jnp.linalg.det(rotation), 1.0, rtol=1e-14)
        np.testing.assert_allclose(_log_rigid(rotation, shift), xi, rtol=1e-9, atol=1e-14)
        np.testing.assert_allclose(
            _act(xi, _act(xi, x, center, 0.3), center, 0.7), _act(xi, x, center), atol=1e-12
        )
        np.testing.assert_allclose(_act(xi, _act(xi, x, center), center, -1.0), x, atol=1e-12)
    # smooth through the identity: the derivative there is the generator
    d = jax.jacfwd(lambda s: _act(jnp.array([0.0, 0.0, 1.0, 2.0, 0.0, 0.0]) * s, x, center))(0.0)
    expected = jnp.cross(jnp.array([0.0, 0.0, 1.0])[None, :], x - center[None, :])
    np.testing.assert_allclose(d, expected + jnp.array([2.0, 0.0, 0.0])[None, :], atol=1e-14)


def test_a_rigidly_turning_filament_is_a_relative_equilibrium_whose_turn_per_period_is_found():
    """The tethered N = 16 filament at A_s = 200 settles into a rigid rotation about its pivot
    (Fig. 3): as a relative orbit, phi_T(x) = R x for any T, with R the turn by Omega T, and
    the state does not change shape in the turning frame (status 2, not an orbit)."""
    import pathlib

    data = pathlib.Path(__file__).parent / "data"
    x0 = jnp.asarray(np.load(data / "tethered_N16_A200_rotating.npy"))
    fil = jaxfil.ActiveFilament.from_activity_number(200.0, n_beads=16, boundary="tethered")
    period = 2000.0
    cycle = jaxfil.limit_cycle(
        fil, x0, period, relative=True, tol=1e-6, rtol=1e-9, atol=1e-11, throw=False
    )
    assert float(cycle.residual) <= 1e-6 and int(cycle.status) == 2
    turn = np.asarray(jaxfil.angular_velocity(fil, cycle.positions)) * float(cycle.period)
    np.testing.assert_allclose(cycle.rigid_motion[:3], turn, rtol=1e-6)
    np.testing.assert_allclose(cycle.rigid_motion[3:], 0.0, atol=1e-15)
    np.testing.assert_allclose(cycle.rigid_center, x0[0], atol=1e-12)
    with pytest.raises(RuntimeError, match="relative equilibrium"):
        jaxfil.limit_cycle(fil, x0, period, relative=True, tol=1e-6, rtol=1e-9, atol=1e-11)
    with pytest.raises(ValueError, match="`relative=True` is solved by"):
        jaxfil.limit_cycle(fil, x0, period, relative=True, method="krylov")
    with pytest.raises(ValueError, match="`relative=True` needs an ActiveFilament"):
        jaxfil.limit_cycle(_system(), jnp.array([0.7, 0.0, 0.1]), 4.0, relative=True)


class VanDerPol(eqx.Module):
    r"""$\ddot x - \mu(1 - x^2)\dot x + x = 0$: a limit cycle rich in harmonics."""

    mu: jax.Array

    def __call__(self, y):
        x, v = y
        return jnp.stack([v, self.mu * (1.0 - x * x) * v - x])


def test_states_between_the_saved_phases_are_those_of_the_flow():
    """`LimitCycle.at` (a Fourier series through the K saved phases) against a direct solve,
    at times between the phases, before the first and beyond one period; and its derivative
    in time is the vector field."""
    import diffrax

    sys = VanDerPol(jnp.asarray(1.0))
    cycle = jaxfil.limit_cycle(sys, jnp.array([2.0, 0.0]), 6.6, tol=1e-10, n_phases=64)
    period = float(cycle.period)
    np.testing.assert_allclose(period, 6.6632868593, rtol=1e-8)  # the known vdP(1) period
    times = jnp.array([0.0, 0.1234, 0.37, 0.81, 1.0, 1.61, 2.5]) * period
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(lambda t, y, args: sys(y)),
        diffrax.Tsit5(),
        0.0,
        float(times[-1]),
        0.01,
        cycle.positions,
        saveat=diffrax.SaveAt(ts=times),
        stepsize_controller=diffrax.PIDController(rtol=1e-11, atol=1e-12),
        max_steps=100_000,
    )
    np.testing.assert_allclose(cycle.at(times), sol.ys, atol=2e-6)
    np.testing.assert_allclose(cycle.at(-0.3 * period), cycle.at(0.7 * period), atol=1e-12)
    np.testing.assert_allclose(cycle.at(jnp.arange(64) * period / 64), cycle.orbit, atol=1e-12)
    rate = jax.jacfwd(cycle.at)(jnp.asarray(0.37 * period))
    np.testing.assert_allclose(rate, sys(sol.ys[2]), atol=1e-4)


def test_states_of_a_relative_orbit_turn_with_it_beyond_one_period():
    """On the rigid rotation of the tethered N = 16 filament (a relative orbit whose shape does
    not change), `at(t)` is the saved state turned by Omega t, as a run gives it."""
    import pathlib

    data = pathlib.Path(__file__).parent / "data"
    x0 = jnp.asarray(np.load(data / "tethered_N16_A200_rotating.npy"))
    fil = jaxfil.ActiveFilament.from_activity_number(200.0, n_beads=16, boundary="tethered")
    cycle = jaxfil.limit_cycle(
        fil, x0, 2000.0, relative=True, tol=1e-6, rtol=1e-9, atol=1e-11, throw=False
    )
    times = jnp.array([750.0, 2000.0, 4500.0])  # saves 3, 8, 18 of the run
    run = jaxfil.simulate(fil, cycle.positions, 4500.0, n_saves=19, rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(cycle.at(times), run.positions[jnp.array([3, 8, 18])], atol=1e-4)


@pytest.mark.parametrize("boundary", ["tethered", "clamped", "free"])
def test_newton_steps_stay_off_the_symmetry_directions_away_from_the_orbit(boundary):
    """Away from an orbit a symmetry direction g is not null for M - I: (M - I) g is of the
    size of the residual. The Newton matrix's generator rows keep the least-squares step off
    g; without them the step along g is residual / |(M - I) g|, of order one (a turn of about
    a radian applied linearly, every bond stretched), which blew the tethered N = 32 beat up
    from a residual of 0.13. The translations of a tethered or clamped chain (the pivot is part
    of the state) are null everywhere, to the solve's tolerance only: their rows pin the
    pivot. Here M - I is -1 off the generators and eps on them."""
    from jaxfil._limit_cycle import _bordered, _generators, _lstsq

    n = 8
    fil = jaxfil.ActiveFilament.from_activity_number(200.0, n_beads=n, boundary=boundary)
    rng = np.random.default_rng(3)
    x = jnp.asarray(jaxfil.straight(n, 4.0, perturbation=0.3, seed=2))
    end = x + 0.01 * jnp.asarray(rng.standard_normal(x.shape))
    gens = np.asarray(_generators(fil, x)).reshape(-1, 3 * n)
    q = np.linalg.qr(gens.T)[0]  # orthonormal basis of the symmetry directions
    eps = 1e-6
    m = np.eye(3 * n) - (np.eye(3 * n) - q @ q.T) + eps * q @ q.T  # M, so M - I as above
    if boundary != "free":  # the pivot never moves: its rows of M are those of I
        end = end.at[0].set(x[0])
        m[:3] = np.eye(3 * n)[:3]
    jac = _bordered(fil, x, end, jnp.asarray(m))
    r = end - x
    rhs = -jnp.concatenate([r.reshape(-1), jnp.zeros(jac.shape[0] - 3 * n)])
    step = np.asarray(_lstsq(jac, rhs, 1e-9))[: 3 * n]
    if boundary == "free":
        assert np.max(np.abs(q.T @ step)) < 1e-4 * float(jnp.linalg.norm(r))
    else:  # the translations' rows hold the pivot instead; off the turns all the same
        assert np.max(np.abs(step[:3])) < 1e-3 * float(jnp.linalg.norm(r))
        turns = np.linalg.qr(gens[3:].T)[0]
        assert np.max(np.abs(turns.T @ step)) < 1e-4 * float(jnp.linalg.norm(r))
    # off the generators the step is the residual's part there (up to the flow direction)
    off = step - q @ (q.T @ step)
    assert np.linalg.norm(off) < 2.0 * float(jnp.linalg.norm(r))
    assert jac.shape == (3 * n + 1 + gens.shape[0], 3 * n + 1)
