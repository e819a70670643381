"""Suspensions of many filaments, and the blocked closed-form WCA self-avoidance."""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxfil
from jaxfil import _hydro as hydro
from jaxfil._potentials import wca_pair_energy

A, ETA = 1.0, 1.0 / 6.0


@eqx.filter_jit
def velocity(model, r):
    """`model.velocity`, compiled (eager dispatch of the model graph is slow)."""
    return model.velocity(r)


@eqx.filter_jit
def forces(model, r):
    return model.forces(r)


def dense_wca_energy(positions, strength, sigma):
    """The former dense `self_avoidance_energy` (all pairs at once), kept as the reference."""
    n = positions.shape[0]
    i = jnp.arange(n)
    pairs = (i[None, :] - i[:, None]) >= 2
    d = positions[:, None, :] - positions[None, :, :]
    u = jax.vmap(jax.vmap(lambda x: wca_pair_energy(x, strength, sigma)))(
        jnp.where(pairs[..., None], d, 2.0 * sigma)
    )
    return jnp.sum(jnp.where(pairs, u, 0.0))


def crumpled_chain(n, seed, radius=None):
    """A random walk of bond 4 confined to a sphere, no two beads closer than 1.6: many
    non-bonded beads within WCA range (2^(1/6) 2 = 2.24), none near-coincident."""
    rng = np.random.default_rng(seed)
    radius = radius or 2.2 * n ** (1 / 3)
    r = [np.zeros(3)]
    while len(r) < n:
        step = rng.standard_normal(3)
        x = r[-1] + 4.0 * step / np.linalg.norm(step)
        if np.linalg.norm(x) < radius and np.linalg.norm(np.array(r) - x, axis=1).min() > 1.6:
            r.append(x)
    return jnp.asarray(np.array(r))


def wavy(n, seed, offset=(0.0, 0.0, 0.0)):
    return jaxfil.straight(n, perturbation=0.6, seed=seed) + jnp.asarray(offset)[None]


# ----------------------------------------------------------------------------------------------
# Self-avoidance: blocked closed form against the former dense autodiff form.


@pytest.mark.parametrize("block_size", [0, 7])
def test_blocked_closed_form_wca_equals_dense_autodiff(block_size):
    r = crumpled_chain(24, seed=3)
    eps, sigma = 1.3, 2.0
    ref_u = dense_wca_energy(r, eps, sigma)
    ref_f = jax.jit(lambda q: -jax.grad(dense_wca_energy)(q, eps, sigma))(r)
    assert float(ref_u) > 0
    energy = functools.partial(
        jaxfil.self_avoidance_energy, strength=eps, sigma=sigma, block_size=block_size
    )
    forces = functools.partial(
        jaxfil.self_avoidance_forces, strength=eps, sigma=sigma, block_size=block_size
    )
    scale = float(jnp.abs(ref_f).max())
    np.testing.assert_allclose(jax.jit(energy)(r), ref_u, rtol=1e-13)
    np.testing.assert_allclose(jax.jit(forces)(r), ref_f, rtol=0, atol=1e-13 * scale)
    g = jax.jit(jax.grad(energy))(r)  # autodiff of the blocked energy
    np.testing.assert_allclose(-g, ref_f, rtol=0, atol=1e-13 * scale)
    if block_size == 0:
        return
    # derivatives of the closed-form forces: no NaN from the padded rows of the last block,
    # forward or reverse, and the parameter derivative
    ref_h = jax.jit(jax.jacfwd(lambda q: -jax.grad(dense_wca_energy)(q, eps, sigma)))(r)
    h = jax.jit(jax.jacfwd(forces))(r)
    np.testing.assert_allclose(h, ref_h, rtol=0, atol=1e-12 * float(jnp.abs(ref_h).max()))
    ct = jnp.asarray(np.random.default_rng(0).standard_normal(r.shape))
    vjp = jax.jit(jax.grad(lambda q: jnp.sum(ct * forces(q))))(r)
    np.testing.assert_allclose(vjp, jnp.einsum("ni,nipj->pj", ct, ref_h), atol=1e-11 * scale)
    d_eps = jax.jit(
        jax.jacfwd(lambda e: jaxfil.self_avoidance_forces(r, e, sigma, block_size=block_size))
    )(eps)
    np.testing.assert_allclose(d_eps, ref_f / eps, rtol=0, atol=1e-13 * scale)


def test_chain_length_excludes_only_bonds_within_a_filament():
    # two chains of 4 beads, bonds of 2.1 (inside the WCA range): bonded pairs never interact,
    # but the last bead of chain 0 and the first of chain 1 (consecutive indices) do
    eps, sigma = 1.0, 2.0
    chain = jnp.asarray([[2.1 * i, 0.0, 0.0] for i in range(4)])
    other = chain + jnp.asarray([[4 * 2.1, 0.0, 0.0]])
    r = jnp.concatenate([chain, other])
    assert float(jaxfil.self_avoidance_energy(chain, eps, sigma)) == 0.0
    u = jax.jit(
        functools.partial(jaxfil.self_avoidance_energy, strength=eps, sigma=sigma, chain_length=4)
    )(r)
    pair = wca_pair_energy(jnp.asarray([2.1, 0.0, 0.0]), eps, sigma)
    np.testing.assert_allclose(u, pair, rtol=1e-14)
    assert float(jaxfil.self_avoidance_energy(r, eps, sigma)) == 0.0  # one chain of 8: bonded
    with pytest.raises(ValueError, match="chain_length"):
        jaxfil.self_avoidance_energy(r, eps, sigma, chain_length=3)


# ----------------------------------------------------------------------------------------------
# Suspensions.


def test_suspension_of_one_filament_equals_active_filament():
    for kwargs in ({"self_propulsion": 0.05, "tangential_force": 0.01},):
        fil = jaxfil.ActiveFilament(n_beads=24, stresslet=0.3, **kwargs)
        r = crumpled_chain(24, seed=5)
        assert float(fil._self_avoidance_energy(r)) > 0
        sus = jaxfil.Suspension(fil, 1)
        want = velocity(fil, r)
        got = velocity(sus, r[None])[0]
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-14 * float(jnp.abs(want).max()))
        np.testing.assert_allclose(sus.energy(r[None]), fil.energy(r), rtol=1e-14)


def _coupling(fil, target, source):
    """Velocity of `target`'s beads due to `source`'s forces and stresslets, direct kernels."""
    f, s = fil.forces(source), fil.stresslets(source)
    kf = functools.partial(hydro._pair_velocity_from_force, a=A, eta=ETA)
    ks = functools.partial(hydro._pair_velocity_from_stresslet, a=A)

    def one(y):
        x = y[None] - source
        return jnp.sum(jax.vmap(kf)(x, f) + jax.vmap(ks)(x, s), axis=0)

    return jax.vmap(one)(target)


def test_far_apart_filaments_move_independently_plus_pair_coupling():
    fil = jaxfil.ActiveFilament(n_beads=10, stresslet=0.3)
    sus = jaxfil.Suspension(fil, 2)
    first = wavy(10, 1)
    coupling = []
    for distance in (200.0, 400.0):
        second = wavy(10, 2, offset=(0.0, distance, 0.0))
        v = velocity(sus, jnp.stack([first, second]))
        alone = [velocity(fil, first), velocity(fil, second)]
        coupling_fn = eqx.filter_jit(_coupling)
        direct = [coupling_fn(fil, first, second), coupling_fn(fil, second, first)]
        for k in range(2):
            np.testing.assert_allclose(
                v[k] - alone[k], direct[k], rtol=0, atol=1e-13 * float(jnp.abs(alone[k]).max())
            )
        coupling.append(float(jnp.abs(v[0] - alone[0]).max()))
    # net force zero: the leading far field is a force dipole / stresslet, ~ 1/D^2
    assert 0 < coupling[1] < coupling[0]
    assert coupling[0] / coupling[1] == pytest.approx(4.0, rel=0.1)


def test_wca_acts_between_filaments_in_contact():
    fil = jaxfil.ActiveFilament(n_beads=6, stresslet=0.0)
    sus = jaxfil.Suspension(fil, 2)
    first = jaxfil.straight(6)
    second = first + jnp.asarray([[0.0, 2.1, 0.0]])  # each bead faces one bead at 2.1 < 2^(1/6) 2
    r = jnp.stack([first, second])
    f = forces(sus, r)
    du = jax.grad(lambda y: wca_pair_energy(jnp.asarray([0.0, y, 0.0]), 1.0, 2.0))(2.1)
    want = jnp.zeros((6, 3)).at[:, 1].set(du)  # pushed apart: -dU/dy on the lower filament
    np.testing.assert_allclose(f[0], want, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(f[1], -want, rtol=1e-13, atol=1e-15)
    assert float(du) < 0
    np.testing.assert_allclose(sus.energy(r), 6 * wca_pair_energy(jnp.asarray([0, 2.1, 0]), 1, 2))


def test_suspension_forces_balance_and_blocks_agree():
    fil = jaxfil.ActiveFilament(n_beads=12, stresslet=0.3, self_propulsion=0.02)
    r = crumpled_chain(36, seed=7).reshape(3, 12, 3)
    sus = jaxfil.Suspension(fil, 3, block_size=0)
    f = forces(sus, r)
    scale = float(jnp.abs(f).max())
    np.testing.assert_allclose(jnp.sum(f, axis=(0, 1)), 0.0, atol=1e-13 * scale)
    torque = jnp.sum(jnp.cross(r, f), axis=(0, 1))
    np.testing.assert_allclose(torque, 0.0, atol=1e-12 * scale * float(jnp.abs(r).max()))
    g = -eqx.filter_jit(lambda m, q: jax.grad(m.energy)(q))(sus, r)
    np.testing.assert_allclose(f, g, rtol=0, atol=1e-13 * scale)
    v = velocity(sus, r)
    blocked = velocity(jaxfil.Suspension(fil, 3, block_size=8), r)
    np.testing.assert_allclose(blocked, v, rtol=0, atol=1e-12 * float(jnp.abs(v).max()))


def test_suspension_rejects_bad_shapes():
    with pytest.raises(ValueError, match="n_filaments"):
        jaxfil.Suspension(jaxfil.ActiveFilament(n_beads=5), 0)
    with pytest.raises(ValueError, match="block_size"):
        jaxfil.Suspension(jaxfil.ActiveFilament(n_beads=5), 2, block_size=-1)
    sus = jaxfil.Suspension(jaxfil.ActiveFilament(n_beads=5), 2)
    with pytest.raises(ValueError, match=r"\(2, 5, 3\)"):
        sus.velocity(jnp.zeros((10, 3)))


def test_lattice_suspension_is_seedable_and_non_overlapping():
    r = jaxfil.lattice_suspension(8, 10, 4.0, spacing=25.0, seed=3, perturbation=0.1)
    assert r.shape == (8, 10, 3)
    np.testing.assert_array_equal(
        r, jaxfil.lattice_suspension(8, 10, 4.0, spacing=25.0, seed=3, perturbation=0.1)
    )
    assert not np.allclose(r, jaxfil.lattice_suspension(8, 10, 4.0, spacing=25.0, seed=4))
    flat = np.asarray(r).reshape(-1, 3)
    owner = np.repeat(np.arange(8), 10)
    d = np.linalg.norm(flat[:, None] - flat[None], axis=-1)
    assert d[owner[:, None] != owner[None]].min() > 2 ** (1 / 6) * 2.0
    bonds = np.linalg.norm(
        np.diff(np.asarray(jaxfil.lattice_suspension(3, 10, 4.0)), axis=1), axis=-1
    )
    np.testing.assert_allclose(bonds, 4.0)
    with pytest.raises(ValueError, match="increase `spacing`"):
        jaxfil.lattice_suspension(27, 30, 4.0, spacing=5.0, max_tries=5)


def test_short_suspension_solve_runs_deterministic_and_brownian():
    fil = jaxfil.ActiveFilament(n_beads=6, stresslet=0.4)
    sus = jaxfil.Suspension(fil, 2)
    r0 = jaxfil.lattice_suspension(2, 6, 4.0, spacing=12.0, seed=1, perturbation=0.3)
    traj = jaxfil.simulate_suspension(sus, r0, 20.0, n_saves=5)
    assert traj.positions.shape == (5, 2, 6, 3) and traj.stats["num_steps"] > 0
    assert bool(jnp.all(jnp.isfinite(traj.positions)))
    # a second call with new positions reuses the compiled solve
    n_compiled = jaxfil._integrate._solve_ode._cached._cache_size()
    jaxfil.simulate_suspension(sus, r0 + 0.01, 20.0, n_saves=5)
    assert jaxfil._integrate._solve_ode._cached._cache_size() == n_compiled

    hot = jaxfil.simulate_suspension(sus, r0, 1.0, n_saves=3, temperature=0.05, key=0, dt=0.1)
    again = jaxfil.simulate_suspension(sus, r0, 1.0, n_saves=3, temperature=0.05, key=0, dt=0.1)
    assert hot.positions.shape == (3, 2, 6, 3)
    np.testing.assert_array_equal(hot.positions, again.positions)
    assert not np.allclose(hot.positions[-1], traj.positions[0])
    with pytest.raises(jaxfil.SolveError):
        jaxfil.simulate_suspension(sus, r0, 1e3, n_saves=2, max_steps=2)


def test_suspension_vector_field_is_jittable_and_differentiable():
    fil = jaxfil.ActiveFilament(n_beads=5, stresslet=0.3)
    sus = jaxfil.Suspension(fil, 2)
    r = jaxfil.lattice_suspension(2, 5, 4.0, spacing=9.0, seed=2, perturbation=0.2)
    v = eqx.filter_jit(lambda m, y: m.vector_field(0.0, y, None))(sus, r)
    np.testing.assert_allclose(v, velocity(sus, r), rtol=1e-13, atol=1e-16)
    d_s0 = eqx.filter_jit(eqx.filter_grad(lambda s: jnp.sum(s.velocity(r) ** 2)))(sus)
    assert float(jnp.abs(d_s0.filament.stresslet)) > 0


@pytest.mark.parametrize(
    ("boundary", "hydrodynamics"), [("free", "full"), ("tethered", "full"), ("tethered", "local")]
)
def test_suspension_velocity_jacobian_is_exact(boundary, hydrodynamics):
    """The structured Jacobian of all beads (pair tables, the force Jacobian with WCA between
    filaments, the joint pins) equals `jax.jacfwd` of the velocity: three active, motile
    filaments, two of them within WCA range of each other."""
    fil = jaxfil.ActiveFilament(
        n_beads=5,
        boundary=boundary,
        hydrodynamics=hydrodynamics,
        stresslet=0.4,
        self_propulsion=0.1,
        tangential_force=0.05,
    )
    first = wavy(5, 1)
    r = jnp.stack([first, first + jnp.array([[0.3, 2.1, 0.2]]), wavy(5, 2, (3.0, -9.0, 1.0))])
    sus = jaxfil.Suspension(fil, 3)
    wca = sus.forces(r) - jax.vmap(fil.forces)(r)
    assert np.abs(wca).max() > 0.1  # the filaments touch
    exact = eqx.filter_jit(lambda m, y: jax.jacfwd(m.velocity_unchecked)(y))(sus, r)
    jac = eqx.filter_jit(lambda m, y: m.velocity_jacobian(y))(sus, r)
    assert np.abs(exact[0, :, :, 1]).max() > 1e-3 * np.abs(exact).max()  # coupled
    np.testing.assert_allclose(jac, exact, rtol=0, atol=1e-14 * np.abs(exact).max())
    np.testing.assert_allclose(
        sus.vector_field_jacobian(0.0, r), jac, rtol=0, atol=1e-14 * np.abs(exact).max()
    )
    if boundary != "free":
        assert np.abs(jac[:, 0]).max() == 0.0  # the pins do not move


def test_pinned_suspension_newton_with_the_members_jacobian_matches_explicit():
    """Three tethered filaments side by side: the implicit solve whose Newton matrix is each
    filament's own exact Jacobian, as if it were alone (couplings left out), reaches the
    explicit solve's answer; a Rosenbrock method refuses it."""
    import diffrax

    fil = jaxfil.ActiveFilament(n_beads=4, boundary="tethered", stresslet=0.3)
    r0 = jnp.stack([wavy(4, k, (0.0, 10.0 * k, 0.0)) for k in range(3)])
    sus = jaxfil.Suspension(fil, 3, jacobian="members")
    # the whole exact Jacobian (structured; equal to `jax.jacfwd`, tested above)
    exact = eqx.filter_jit(lambda m, y: m.velocity_jacobian(y))(jaxfil.Suspension(fil, 3), r0)
    approx = sus.vector_field_jacobian(0.0, r0, None)
    for k in range(3):  # each block is the filament alone, its neighbours' share left out
        alone = fil.velocity_jacobian(r0[k])
        np.testing.assert_allclose(approx[k, :, :, k], alone, rtol=0, atol=1e-14)
        left_out = np.abs(exact[k, :, :, k] - alone).max() / np.abs(alone).max()
        assert 1e-5 < left_out < 1e-2
    assert np.abs(approx[0, :, :, 1]).max() == 0.0 < np.abs(exact[0, :, :, 1]).max()
    kw = {"n_saves": 3, "rtol": 1e-9, "atol": 1e-11}
    implicit = jaxfil.simulate_suspension(sus, r0, 40.0, solver=jaxfil.default_solver(), **kw)
    explicit = jaxfil.simulate_suspension(sus, r0, 40.0, solver=diffrax.Tsit5(), **kw)
    moved = np.abs(explicit.positions[-1] - r0).max()
    assert moved > 0.1
    np.testing.assert_allclose(implicit.positions, explicit.positions, atol=1e-7 * moved)
    with pytest.raises(ValueError, match="Rosenbrock"):
        jaxfil.simulate_suspension(sus, r0, 1.0, solver=jaxfil.Rodas5P())
    with pytest.raises(ValueError, match="`jacobian` must be"):
        jaxfil.Suspension(fil, 3, jacobian="diagonal")
