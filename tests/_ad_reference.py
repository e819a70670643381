"""Independent reference: the kernels built by automatic differentiation of the Oseen tensor.

Nothing here uses jaxfil: G, its Laplacian, gradient and curl are taken by `jax.jacfwd`, and the
Faxen operators are applied literally, F^l = 1 + a^2/(4l + 6) lap.
"""

import jax
import jax.numpy as jnp


def oseen(x):
    """G_ij(x) = delta_ij / r + x_i x_j / r^3."""
    r = jnp.sqrt(jnp.sum(x * x))
    return jnp.eye(3) / r + jnp.outer(x, x) / r**3


def laplacian(f):
    """Laplacian of a (tensor-valued) function of x in R^3."""

    def lap(x):
        h = jax.jacfwd(jax.jacfwd(f))(x)  # shape f(x).shape + (3, 3)
        return jnp.trace(h, axis1=-2, axis2=-1)

    return lap


def faxen(f, a, order):
    """F^l f = f + a^2/(4l+6) lap f, l = order."""
    c = a**2 / (4 * order + 6)
    lap = laplacian(f)
    return lambda x: f(x) + c * lap(x)


def curl(v):
    """curl of a vector field v: R^3 -> R^3."""

    def c(x):
        j = jax.jacfwd(v)(x)  # j[i, k] = d v_i / d x_k
        return jnp.array([j[2, 1] - j[1, 2], j[0, 2] - j[2, 0], j[1, 0] - j[0, 1]])

    return c


def grad_oseen_contract(s):
    """x -> (grad G : s)_i = d_k G_ij(x) s_jk."""

    def g(x):
        dG = jax.jacfwd(oseen)(x)  # dG[i, j, k] = d_k G_ij
        return jnp.einsum("ijk,jk->i", dG, s)

    return g


# One-pair couplings, x = receiver - source.


def stokeslet_flow(f, a, eta):
    return lambda x: faxen(oseen, a, 0)(x) @ f / (8 * jnp.pi * eta)


def rpy_velocity(f, a, eta):
    return lambda x: faxen(faxen(oseen, a, 0), a, 0)(x) @ f / (8 * jnp.pi * eta)


def rotlet_flow(t, eta):
    # v = (1/(8 pi eta)) (1/2) curl (G . T)
    return lambda x: 0.5 * curl(lambda y: oseen(y) @ t)(x) / (8 * jnp.pi * eta)


def stresslet_flow(s, a):
    return lambda x: -(7 * a**3 / 6) * faxen(grad_oseen_contract(s), a, 1)(x)


def stresslet_velocity(s, a):
    return lambda x: -(7 * a**3 / 6) * faxen(faxen(grad_oseen_contract(s), a, 1), a, 0)(x)


def quadrupole_flow(q, a):
    return lambda x: -(a**3 / 4) * laplacian(oseen)(x) @ q
