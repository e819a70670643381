"""Blocked pair sums (`block_size`) equal the direct all-pairs form to round-off, also under AD."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import random_traceless_symmetric

import jaxfil
from jaxfil import _hydro

A, ETA = 1.3, 0.7
RTOL = 1e-12


def _chain(rng, n, coincident=True):
    """A random-walk chain (spatially coherent, like a filament), with one overlapping pair and
    one pair of coincident beads, so every branch of the kernels (far, overlap, r = 0) is hit."""
    steps = rng.standard_normal((n, 3)) * 1.2 + np.array([2.5 * A, 0.0, 0.0])
    r = np.cumsum(steps, axis=0)
    r[4] = r[2] + 0.3 * A  # overlapping, r < 2a
    if coincident:
        r[7] = r[5]  # coincident non-self pair
    return jnp.asarray(r)


def _inputs(rng, n, coincident=True):
    r = _chain(rng, n, coincident)
    F = jnp.asarray(rng.standard_normal((n, 3)))
    s = jnp.asarray(random_traceless_symmetric(rng, n))
    return r, F, s


def _close(x, y, rtol=RTOL):
    scale = float(jnp.max(jnp.abs(y)))
    np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=0, atol=rtol * scale)


@functools.partial(jax.jit, static_argnames=("faxen", "block_size"))
def _both(r, F, s, faxen, block_size):
    return (
        jaxfil.velocity_from_forces(r, F, A, ETA, faxen=faxen, block_size=block_size),
        jaxfil.velocity_from_stresslets(r, s, A, faxen=faxen, block_size=block_size),
    )


@pytest.mark.parametrize("faxen", [True, False], ids=["faxen", "no-faxen"])
def test_blocked_bead_velocities_equal_direct(rng, faxen):
    n = 45  # not a multiple of the block sizes
    r, F, s = _inputs(rng, n)
    vf_direct, vs_direct = _both(r, F, s, faxen, 0)
    for block_size in (7, 16):
        vf, vs = _both(r, F, s, faxen, block_size)
        _close(vf, vf_direct)
        _close(vs, vs_direct)
        assert np.all(np.isfinite(np.asarray(vs)))


def test_one_block_and_oversized_block_equal_direct(rng):
    r, F, s = _inputs(rng, 20)
    vf_direct, vs_direct = _both(r, F, s, True, 0)
    for b in (20, 1000):
        vf, vs = _both(r, F, s, True, b)
        _close(vf, vf_direct)
        _close(vs, vs_direct)


def test_blocked_flows_equal_direct(rng):
    r, F, s = _inputs(rng, 12)
    points = jnp.asarray(rng.uniform(-5.0, 30.0, size=(37, 3)))
    q = F

    @functools.partial(jax.jit, static_argnames="b")
    def flows(points, r, F, s, q, b):
        return (
            jaxfil.flow_from_forces(points, r, F, A, ETA, block_size=b),
            jaxfil.flow_from_stresslets(points, r, s, A, block_size=b),
            jaxfil.flow_from_quadrupoles(points, r, q, A, block_size=b),
        )

    for blocked, direct in zip(
        flows(points, r, F, s, q, 8), flows(points, r, F, s, q, 0), strict=True
    ):
        _close(blocked, direct)


def test_default_is_direct_at_small_n_and_blocked_above_threshold(rng):
    assert _hydro.resolve_block_size(None, _hydro.AUTO_BLOCK_THRESHOLD) is None
    assert _hydro.resolve_block_size(None, 4 * _hydro.AUTO_BLOCK_THRESHOLD) > 0
    # the default path for small filaments is bit-for-bit the direct form
    r, F, s = _inputs(rng, _hydro.MOMENT_FORM_THRESHOLD)
    np.testing.assert_array_equal(
        jaxfil.velocity_from_forces(r, F, A, ETA),
        jaxfil.velocity_from_forces(r, F, A, ETA, block_size=0),
    )
    # above MOMENT_FORM_THRESHOLD the velocity sums are one block in the moment form
    n = _hydro.MOMENT_FORM_THRESHOLD + 1
    r, F, s = _inputs(rng, n)
    np.testing.assert_array_equal(
        jaxfil.velocity_from_forces(r, F, A, ETA),
        jaxfil.velocity_from_forces(r, F, A, ETA, block_size=n),
    )
    np.testing.assert_array_equal(
        jaxfil.velocity_from_stresslets(r, s, A),
        jaxfil.velocity_from_stresslets(r, s, A, block_size=n),
    )
    _close(
        jaxfil.velocity_from_forces(r, F, A, ETA),
        jaxfil.velocity_from_forces(r, F, A, ETA, block_size=0),
    )


def test_gradients_through_blocked_path_equal_direct(rng):
    faxen = True
    n = 19
    # no coincident pair: the kernels have a kink at r = 0, where any finite slope is "right"
    r, F, s = _inputs(rng, n, coincident=False)
    w = jnp.asarray(rng.standard_normal((n, 3)))
    dr = jnp.asarray(rng.standard_normal((n, 3)))

    def loss(r, F, s, b):
        v = jaxfil.velocity_from_forces(r, F, A, ETA, faxen=faxen, block_size=b)
        v = v + jaxfil.velocity_from_stresslets(r, s, A, faxen=faxen, block_size=b)
        return jnp.sum(w * v)

    grad = jax.jit(jax.grad(loss, argnums=(0, 1, 2)), static_argnums=3)
    g_blocked = grad(r, F, s, 8)
    g_direct = grad(r, F, s, 0)
    for gb, gd in zip(g_blocked, g_direct, strict=True):
        assert np.all(np.isfinite(np.asarray(gb)))
        _close(gb, gd, rtol=1e-11)
    # forward mode
    jvp = jax.jit(
        lambda x, b: jax.jvp(lambda y: loss(y, F, s, b), (x,), (dr,))[1], static_argnums=1
    )
    t_blocked = jvp(r, 8)
    t_direct = jvp(r, 0)
    np.testing.assert_allclose(float(t_blocked), float(t_direct), rtol=1e-11)


def test_blocked_path_compiles_without_n_squared_buffers():
    """At N = 2048 with blocks of 64 rows the compiled program's temporaries stay O(block x N)
    (the direct form needs several N x N x 3 arrays, > 100 MB each)."""
    n, block = 2048, 64
    r = jax.ShapeDtypeStruct((n, 3), jnp.float64)
    s = jax.ShapeDtypeStruct((n, 3, 3), jnp.float64)

    def both(r, F, s):
        v = jaxfil.velocity_from_forces(r, F, A, ETA, block_size=block)
        return v + jaxfil.velocity_from_stresslets(r, s, A, block_size=block)

    compiled = jax.jit(both).lower(r, r, s).compile()
    temp = compiled.memory_analysis().temp_size_in_bytes
    assert temp < 16 * block * n * 8  # a handful of (block, N) arrays
    assert temp < n * n * 8  # well below even one N x N array


def test_bad_block_size_raises_value_error_naming_it(rng):
    r, F, s = _inputs(rng, 10)
    for bad in (-1, 2.5, "4", True):
        with pytest.raises(ValueError, match="block_size"):
            jaxfil.velocity_from_forces(r, F, A, ETA, block_size=bad)
        with pytest.raises(ValueError, match="block_size"):
            jaxfil.velocity_from_stresslets(r, s, A, block_size=bad)
