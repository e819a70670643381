"""`ActiveFilament(fluid="wall")`: the filament above a no-slip wall, and the CLI's `[fluid]`."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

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


@pytest.mark.parametrize("boundary", ["free", "tethered", "clamped"])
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
    with pytest.raises(ValueError, match="unbounded fluid only"):
        jaxfil.Suspension(fil, 2)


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
