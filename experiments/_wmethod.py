"""A Rosenbrock W-method that keeps its Jacobian over steps, for `bench_wmethod.py`.

Issue 20 asked for "optionally a W-method variant that keeps the Jacobian over steps while
they succeed". This is it, as a diffrax solver beside `jaxfil.Rodas5P` (same transformed
form, same structured Jacobian). It is not in the library: on the project's benchmark
problems it loses to Rodas5P at every tolerance measured (`bench_wmethod.py`), because an
order-3 W-method needs several times Rodas5P's steps, and a kept Jacobian several times more
again.
"""

from typing import ClassVar

import diffrax
import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np
from diffrax._term import WrapTerm

from jaxfil._rosenbrock import check_ode_state
from jaxfil._stage_tangents import _field_jacobian

# ROS34PW2 (Rang & Angermann 2005, "New Rosenbrock W-methods of order 3 for partial
# differential algebraic equations of index 1", BIT 45), as tabulated in PETSc's rosw.c
# (TSROSWRA34PW2): four stages, order 3 for any matrix in place of the Jacobian (a W-method),
# an embedded order-2 solution, stiffly accurate, L-stable, with a dense output of order 3.
# In the untransformed form, (I - h g W) k_i = h f(y0 + sum_j A_ij k_j) + h W sum_j G_ij k_j
# (j < i), y1 = y0 + sum_i b_i k_i.
_W_GAMMA = 0.43586652150845900
_W_A = np.array(
    [
        [0.0, 0.0, 0.0, 0.0],
        [8.7173304301691801e-01, 0.0, 0.0, 0.0],
        [8.4457060015369423e-01, -1.1299064236484185e-01, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
    ]
)
_W_G = np.array(
    [
        [_W_GAMMA, 0.0, 0.0, 0.0],
        [-8.7173304301691801e-01, _W_GAMMA, 0.0, 0.0],
        [-9.0338057013044082e-01, 5.4180672388095326e-02, _W_GAMMA, 0.0],
        [2.4212380706095346e-01, -1.2232505839045147e00, 5.4526025533510214e-01, _W_GAMMA],
    ]
)
_W_B = np.array([2.4212380706095346e-01, -1.2232505839045147e00, 1.5452602553351020e00, _W_GAMMA])
_W_B2 = np.array([3.7810903145819369e-01, -9.6042292212423178e-02, 5.0e-01, 2.1793326075422950e-01])
# dense output y(t0 + s h) = y0 + sum_i (sum_j P[i, j] s^(j + 1)) k_i (P's rows sum to b)
_W_P = np.array(
    [
        [1.0564298455794094, -1.3864882699759573, 0.5721822314575016],
        [2.296429974281067, -8.262611700275677, 4.742931142090097],
        [-1.307599564525376, 7.250979895056055, -4.398120075195578],
        [-1.045260255335102, 2.398120075195581, -0.9169932983520199],
    ]
)
# the same in Hairer & Wanner's transformed variables u = G k (as for Rodas5P above):
# (I / (h g) - W) u_i = f(y0 + sum_j a_ij u_j) + sum_j C_ij / h u_j + h d_i f_t
_W_GINV = np.linalg.inv(_W_G)
_W_a = _W_A @ _W_GINV
_W_C = -np.tril(_W_GINV, -1)
_W_m = _W_B @ _W_GINV
_W_e = (_W_B - _W_B2) @ _W_GINV
_W_H = _W_P.T @ _W_GINV  # (3, 4): the dense output's powers of s from the u
_W_c = _W_A.sum(axis=1)
_W_d = _W_G.sum(axis=1)


class _WInterpolation(diffrax.AbstractLocalInterpolation):
    """The dense output of a ROS34PW2 step: a cubic in s = (t - t0) / (t1 - t0)."""

    t0: jax.Array
    t1: jax.Array
    y0: jax.Array
    q: jax.Array  # (3, *y.shape): the coefficients of s, s^2, s^3

    def evaluate(self, t0, t1=None, left=True):
        del left
        if t1 is not None:
            return self.evaluate(t1) - self.evaluate(t0)
        s = (t0 - self.t0) / (self.t1 - self.t0)
        return self.y0 + s * (self.q[0] + s * (self.q[1] + s * self.q[2]))


class Ros34PW2(diffrax.AbstractAdaptiveSolver):
    r"""A Rosenbrock W-method that keeps its Jacobian and its LU factorisation over steps:
    Rang & Angermann's ROS34PW2, order 3(2), L-stable and stiffly accurate, with a dense output
    of order 3.

    A W-method keeps its order with any matrix in place of the Jacobian, so the step needs no
    fresh one: the Jacobian of the field (exact and structured for the filament, as in
    `Rodas5P`) is evaluated every `jacobian_age` steps, and $\mathbf{I}/(h\gamma) -
    \mathbf{J}$ is factorised again only with a new Jacobian or when the step has changed by
    more than the factor `step_ratio` since the last factorisation (the old factors are then
    those of $\mathbf{J} + \delta\mathbf{I}$, again a valid matrix for a W-method). A step is
    four right-hand sides and four triangular solves. Whether this wins over `Rodas5P` (a new
    Jacobian and LU each step, order 5) depends on the Jacobian's cost and the accuracy asked:
    see `bench_wmethod.py`.

    **Arguments:** `jacobian_age` (>= 1), the steps (accepted or tried) between fresh
    Jacobians (1: an exact Jacobian every step, a plain Rosenbrock method, still of order 3);
    `step_ratio` (> 1), how far $h$ may move from the factorised one.

    The Jacobian and its factors are the solver's state from step to step (`diffrax` keeps
    the state of the last accepted step when a step is rejected, so the next try reuses it
    with a shorter step). Under `jax.vmap` the refresh's `lax.cond` runs both branches. ODEs
    only (`diffrax.ODETerm`), on a single floating-point array state.
    """

    jacobian_age: int = 20
    step_ratio: float = 1.5
    term_structure: ClassVar = diffrax.AbstractTerm
    interpolation_cls: ClassVar = _WInterpolation

    def __check_init__(self):
        if not (isinstance(self.jacobian_age, int) and self.jacobian_age >= 1):
            raise ValueError(f"`jacobian_age` must be an integer >= 1; got {self.jacobian_age}.")
        if not self.step_ratio > 1.0:
            raise ValueError(f"`step_ratio` must be > 1; got {self.step_ratio}.")

    def order(self, terms):
        return 3

    def init(self, terms, t0, t1, y0, args):
        check_ode_state("Ros34PW2", terms, y0)
        n = y0.size
        zeros = jnp.zeros((n, n), y0.dtype)
        # age = jacobian_age: the first step evaluates the Jacobian
        return (zeros, (zeros, jnp.zeros((n,), jnp.int32)), jnp.zeros((), y0.dtype),
                jnp.asarray(self.jacobian_age, jnp.int32))  # fmt: skip

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        del made_jump
        jac_old, lu_old, h_lu, age = solver_state
        jacobian = _field_jacobian(terms, args)

        def field(t, y):
            return terms.vf(t, y, args)

        h = terms.contr(t0, t1)
        dtype = y0.dtype
        n = y0.size
        f0, f_t = jax.jvp(lambda t: field(t, y0), (t0,), (jnp.ones_like(t0),))
        if isinstance(terms, WrapTerm):
            f_t = terms.direction * f_t
        fresh = age >= self.jacobian_age
        jac = jax.lax.cond(fresh, lambda: jacobian(t0, y0), lambda: jac_old)
        ratio = h / jnp.where(h_lu == 0.0, 1.0, h_lu)
        refactor = fresh | (ratio > self.step_ratio) | (ratio < 1.0 / self.step_ratio)
        lu = jax.lax.cond(
            refactor,
            lambda: jsl.lu_factor(jnp.eye(n, dtype=dtype) / (h * _W_GAMMA) - jac),
            lambda: lu_old,
        )
        h_lu = jnp.where(refactor, h, h_lu)
        # the factorised matrix is I / (h_lu g) - J = I / (h g) - (J + delta I)

        def solve(rhs):
            return jsl.lu_solve(lu, rhs.reshape(-1)).reshape(y0.shape)

        a, cc = jnp.asarray(_W_a, dtype), jnp.asarray(_W_C, dtype) / h
        us = []
        for i in range(4):
            if i == 0:
                rhs = f0
            else:
                point = y0 + sum(a[i, j] * us[j] for j in range(i))
                rhs = field(t0 + _W_c[i] * h, point) + sum(cc[i, j] * us[j] for j in range(i))
            rhs = rhs + (h * _W_d[i]) * f_t
            us.append(solve(rhs))
        stacked = jnp.stack(us)
        y1 = y0 + jnp.tensordot(jnp.asarray(_W_m, dtype), stacked, axes=1)
        y_error = jnp.tensordot(jnp.asarray(_W_e, dtype), stacked, axes=1)
        q = jnp.tensordot(jnp.asarray(_W_H, dtype), stacked, axes=1)
        age = jnp.where(fresh, 1, age + 1).astype(jnp.int32)
        dense_info = dict(y0=y0, q=q)
        return y1, y_error, dense_info, (jac, lu, h_lu, age), diffrax.RESULTS.successful
