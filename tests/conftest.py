import jax
import jax.numpy as jnp
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")

import jaxfil  # noqa: E402,F401  (imports after the config so x64 holds everywhere)


def random_configuration(rng, n, a, min_sep, box=None):
    """`n` points in a cube, all pairwise distances > `min_sep` (rejection sampling)."""
    box = box if box is not None else 2.5 * min_sep * n ** (1 / 3)
    pts = []
    while len(pts) < n:
        x = rng.uniform(-box, box, size=3)
        if all(np.linalg.norm(x - p) > min_sep for p in pts):
            pts.append(x)
    return np.array(pts)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


def random_traceless_symmetric(rng, n):
    m = rng.standard_normal((n, 3, 3))
    s = 0.5 * (m + m.transpose(0, 2, 1))
    return s - np.trace(s, axis1=1, axis2=2)[:, None, None] * np.eye(3)[None] / 3.0


def fd_jacobian(f, x, h=1e-6):
    """Central finite-difference Jacobian of `f` at `x`, shape `f(x).shape + x.shape`."""
    x = np.asarray(x)
    cols = []
    for idx in np.ndindex(x.shape):
        e = np.zeros_like(x)
        e[idx] = h
        cols.append(
            (np.asarray(f(jnp.asarray(x + e))) - np.asarray(f(jnp.asarray(x - e)))) / (2 * h)
        )
    return np.stack(cols, axis=-1).reshape(np.shape(f(jnp.asarray(x))) + x.shape)
