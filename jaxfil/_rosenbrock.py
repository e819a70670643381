r"""A linearly implicit (Rosenbrock) solver for stiff ODEs, as a diffrax solver.

An implicit Runge-Kutta step (diffrax's `Kvaerno5`) solves a nonlinear system per stage by
chord-Newton iterations: for the filament, two iterations of each of six implicit stages, 13
right-hand sides a step, with the stage loop's bookkeeping. A Rosenbrock method replaces the
Newton iterations by one linear solve per stage with a single matrix
$\mathbf{W} = \mathbf{I}/(h\gamma) - \mathbf{J}$, $\mathbf{J} = \partial\mathbf{f}/\partial
\mathbf{y}$ at the step's start: one Jacobian, one LU factorisation and one right-hand side per
stage, no iterations, no convergence test that can fail.

`Rodas5P` (Steinebach 2023, "Construction of Rosenbrock-Wanner method Rodas5P and numerical
benchmarks within the Julia differential equations package", BIT 63:27) has eight stages, order
5 with an embedded order-4 solution for the error estimate, is stiffly accurate and L-stable
(its last stages are the solution, so the stiff components are damped as by implicit Euler),
and has a dense output of order 4 from the stages. In the transformed variables of Hairer &
Wanner (Solving ODEs II, Sec. IV.7), with $\mathbf{u}_i = h\sum_j\gamma_{ij}\mathbf{k}_j$,
each stage is

$$\Big(\frac{\mathbf{I}}{h\gamma} - \mathbf{J}\Big)\mathbf{u}_i
  = \mathbf{f}\Big(t_0 + c_i h,\ \mathbf{y}_0 + \sum_{j<i} a_{ij}\mathbf{u}_j\Big)
  + \sum_{j<i}\frac{C_{ij}}{h}\mathbf{u}_j + h\,d_i\,\partial_t\mathbf{f}(t_0, \mathbf{y}_0),$$

and $\mathbf{y}_1 = \mathbf{y}_0 + \sum_j a_{8j}\mathbf{u}_j + \mathbf{u}_8$; the last
increment $\mathbf{u}_8$ is the error estimate. The coefficients are those of the paper (as
tabulated in OrdinaryDiffEq.jl).

The Jacobian is the vector field's own structured one when the field is the bound
`vector_field` of an object whose class defines `vector_field_jacobian` (as `ActiveFilament`
does: exact, in closed form, about the cost of three right-hand sides at N = 32), otherwise
`jax.jacfwd` of the field. The time derivative $\partial_t\mathbf{f}$ comes with the first
stage's right-hand side by one `jax.jvp` (zero, and free, for an autonomous field).

The step is differentiable by JAX like any other code, but its derivative needs the derivative
of the Jacobian (second derivatives of the velocity); derivatives through solves are taken with
`jaxfil._stage_tangents.StageTangentKvaerno5` instead (see `jaxfil.simulate`).
"""

from collections.abc import Callable
from typing import ClassVar

import diffrax
import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np
from diffrax._term import WrapTerm

from ._stage_tangents import _field_jacobian

__all__ = ["Rodas5P", "VariationalRodas5P"]

_GAMMA = 0.21193756319429014
# a[i, j]: stage arguments y0 + sum_j a[i, j] u_j (stages 2-6; stages 7 and 8 add the previous
# increment with weight 1, so that stage 8's argument is the embedded solution)
_A = np.array(
    [
        [0.0, 0.0, 0.0, 0.0, 0.0],
        [3.0, 0.0, 0.0, 0.0, 0.0],
        [2.849394379747939, 0.45842242204463923, 0.0, 0.0, 0.0],
        [-6.954028509809101, 2.489845061869568, -10.358996098473584, 0.0, 0.0],
        [2.8029986275628964, 0.5072464736228206, -0.3988312541770524, -0.04721187230404641, 0.0],
        [
            -7.502846399306121,
            2.561846144803919,
            -11.627539656261098,
            -0.18268767659942256,
            0.030198172008377946,
        ],
    ]
)
# C[i, j] (i > j): the coupling of stage i to the earlier increments u_j, divided by h
_C = np.zeros((8, 7))
_C[1, :1] = [-14.155112264123755]
_C[2, :2] = [-17.97296035885952, -2.859693295451294]
_C[3, :3] = [147.12150275711716, -1.41221402718213, 71.68940251302358]
_C[4, :4] = [165.43517024871676, -0.4592823456491126, 42.90938336958603, -5.961986721573306]
_C[5, :5] = [
    24.854864614690072,
    -3.0009227002832186,
    47.4931110020768,
    5.5814197821558125,
    -0.6610691825249471,
]
_C[6, :6] = [
    30.91273214028599,
    -3.1208243349937974,
    77.79954646070892,
    34.28646028294783,
    -19.097331116725623,
    -28.087943162872662,
]
_C[7, :7] = [
    37.80277123390563,
    -3.2571969029072276,
    112.26918849496327,
    66.9347231244047,
    -40.06618937091002,
    -54.66780262877968,
    -9.48861652309627,
]
_c = np.array([0.0, 0.6358126895828704, 0.4095798393397535, 0.9769306725060716])
_c = np.concatenate([_c, [0.4288403609558664, 1.0, 1.0, 1.0]])
_d = np.array(
    [
        0.21193756319429014,
        -0.42387512638858027,
        -0.3384627126235924,
        1.8046452872882734,
        2.325825639765069,
        0.0,
        0.0,
        0.0,
    ]
)
# dense output: y(t0 + s h) = (1 - s) y0 + s (y1 + (1 - s) (q1 + s (q2 + s q3))), q = H u
_H = np.array(
    [
        [
            25.948786856663858,
            -2.5579724845846235,
            10.433815404888879,
            -2.3679251022685204,
            0.524948541321073,
            1.1241088310450404,
            0.4272876194431874,
            -0.17202221070155493,
        ],
        [
            -9.91568850695171,
            -0.9689944594115154,
            3.0438037242978453,
            -24.495224566215796,
            20.176138334709044,
            15.98066361424651,
            -6.789040303419874,
            -6.710236069923372,
        ],
        [
            11.419903575922262,
            2.8879645146136994,
            72.92137995996029,
            80.12511834622643,
            -52.072871366152654,
            -59.78993625266729,
            -0.15582684282751913,
            4.883087185713722,
        ],
    ]
)


def check_ode_state(name, terms, y0):
    """A linearly implicit solver's `init` checks: one `diffrax.ODETerm` (possibly wrapped by
    diffrax) and one floating-point array state, else a `ValueError` naming what it got."""
    inner = terms.term if isinstance(terms, WrapTerm) else terms
    if type(inner) is not diffrax.ODETerm:
        raise ValueError(
            f"{name} solves ODEs given as one `diffrax.ODETerm`; got {type(inner).__name__}."
        )
    if not (isinstance(y0, jax.Array) and jnp.issubdtype(y0.dtype, jnp.floating)):
        raise ValueError(f"{name} needs the state `y0` as one floating-point array.")


class _RosenbrockInterpolation(diffrax.AbstractLocalInterpolation):
    """The dense output of a Rodas step: a quartic in s = (t - t0) / (t1 - t0)."""

    t0: jax.Array
    t1: jax.Array
    y0: jax.Array  # or a tuple of arrays (`VariationalRodas5P`'s state and tangents)
    y1: jax.Array
    q: jax.Array  # (3, *y.shape), or the tuple of each part's

    def evaluate(self, t0, t1=None, left=True):
        del left
        if t1 is not None:
            return jax.tree.map(lambda a, b: a - b, self.evaluate(t1), self.evaluate(t0))
        s = (t0 - self.t0) / (self.t1 - self.t0)

        def quartic(y0, y1, q):
            inner = q[0] + s * (q[1] + s * q[2])
            return (1.0 - s) * y0 + s * (y1 + (1.0 - s) * inner)

        return jax.tree.map(quartic, self.y0, self.y1, self.q)


# every stage's argument y0 + sum_j A8[i, j] u_j (stages 7 and 8: the previous stage's
# argument plus its increment, so that stage 8's argument is the embedded solution)
_A8 = np.zeros((8, 8))
_A8[:6, :5] = _A
_A8[6] = _A8[5] + np.eye(8)[5]
_A8[7] = _A8[6] + np.eye(8)[6]


def _stages(y0, first, field, solve, h, f_t=None, rolled=False):
    """The eight Rodas5P stages from `y0`: `(y1, increments u_1..u_8)`, the increments stacked
    `(8, *y0.shape)`.

    `first`: the first stage's right-hand side, f at `y0`; `field(i, point)`: stage i's
    right-hand side at its argument `point` (i >= 1); `solve(rhs)`: the solve with
    `I / (h gamma) - J`; `f_t`: df/dt at the start, or `None` for an autonomous field.

    `rolled`: stages 2-8 as one `lax.fori_loop` (`i` then a traced integer), so that the field
    is traced and compiled once instead of seven times: `VariationalRodas5P`'s solve compiles
    in about 60 % of the time (tethered N = 32: 21.4 s -> 12.6 s of XLA) and runs as fast.
    `Rodas5P` keeps the stages unrolled: its solves are the programs that `jaxfil` stores with
    `jax.export`, and with the loop the stored program and the same program jitted directly
    round differently (by 1e-10 relative over a short run), where unrolled they agree to the
    bit (`tests/test_cache.py`)."""
    dtype = y0.dtype
    cc = jnp.asarray(_C, dtype) / h
    d = jnp.asarray(_d, dtype) * h

    def rhs_of(i, rhs):
        return rhs if f_t is None or (not rolled and _d[i] == 0.0) else rhs + d[i] * f_t

    if not rolled:
        a = jnp.asarray(_A, dtype)
        us = []
        point = y0
        for i in range(8):
            if i == 0:
                rhs = first
            else:
                if i < 6:
                    point = y0 + sum(a[i, j] * us[j] for j in range(i))
                else:  # stages 7 and 8: the previous stage's point plus its increment
                    point = point + us[-1]
                rhs = field(i, point) + sum(cc[i, j] * us[j] for j in range(i))
            us.append(solve(rhs_of(i, rhs)))
        return point + us[-1], jnp.stack(us)

    a = jnp.asarray(_A8, dtype)
    us = jnp.zeros((8, *y0.shape), dtype).at[0].set(solve(rhs_of(0, first)))

    def stage(i, us):
        point = y0 + jnp.tensordot(a[i], us, axes=1)
        rhs = field(i, point) + jnp.tensordot(cc[i], us[:7], axes=1)
        return us.at[i].set(solve(rhs_of(i, rhs)))

    us = jax.lax.fori_loop(1, 8, stage, us)
    return y0 + jnp.tensordot(a[7], us, axes=1) + us[7], us


class Rodas5P(diffrax.AbstractAdaptiveSolver):
    r"""Steinebach's Rodas5P: an L-stable, stiffly accurate Rosenbrock method of order 5(4)
    with a dense output of order 4 (see `jaxfil._rosenbrock`).

    Per step: one Jacobian of the vector field, one LU factorisation, eight right-hand sides and
    eight triangular solves. Use it like any diffrax solver with a step-size controller, e.g.
    `jaxfil.simulate(fil, r0, t, solver=jaxfil.Rodas5P())` or `diffrax.diffeqsolve(
    diffrax.ODETerm(f), jaxfil.Rodas5P(), ..., stepsize_controller=diffrax.PIDController(...))`.
    ODEs only (`diffrax.ODETerm`), on a single floating-point array state.
    """

    term_structure: ClassVar = diffrax.AbstractTerm
    interpolation_cls: ClassVar = _RosenbrockInterpolation

    def order(self, terms):
        return 5

    def init(self, terms, t0, t1, y0, args):
        check_ode_state("Rodas5P", terms, y0)
        return None

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        del solver_state, made_jump
        jacobian = _field_jacobian(terms, args)

        def field(t, y):
            return terms.vf(t, y, args)

        h = terms.contr(t0, t1)  # the signed step in the field's own time
        dtype = y0.dtype
        # the first stage's right-hand side and, with it, df/dt (zero for an autonomous field)
        f0, f_t = jax.jvp(lambda t: field(t, y0), (t0,), (jnp.ones_like(t0),))
        if isinstance(terms, WrapTerm):
            f_t = terms.direction * f_t
        n = y0.size
        w = jnp.eye(n, dtype=dtype) / (h * _GAMMA) - jacobian(t0, y0)
        lu = jsl.lu_factor(w)

        def solve(rhs):
            return jsl.lu_solve(lu, rhs.reshape(-1)).reshape(y0.shape)

        y1, us = _stages(y0, f0, lambda i, y: field(t0 + _c[i] * h, y), solve, h, f_t)
        y_error = us[-1]
        q = jnp.tensordot(jnp.asarray(_H, dtype), us, axes=1)
        dense_info = dict(y0=y0, y1=y1, q=q)
        # a singular W or a blown-up stage gives a non-finite error estimate, which the
        # step-size controller rejects (a shorter step)
        return y1, y_error, dense_info, None, diffrax.RESULTS.successful


def _lagrange(nodes, s, derivative=False):
    """The Lagrange basis of `nodes` at `s` (or its derivative in `s`): `(len(nodes),)`."""
    basis = []
    for k in nodes:
        others = [m for m in nodes if m != k]
        poly = np.polynomial.Polynomial.fromroots(others) / np.prod([k - m for m in others])
        basis.append((poly.deriv() if derivative else poly)(s))
    return np.array(basis, dtype=float)


def _interpolation(nodes):
    """The polynomial in s through the Jacobians at `nodes` (0 and 1 among them): its weights
    at the stage times c_i `(8, len(nodes))` and of its slope at s = 0."""
    return np.stack([_lagrange(nodes, c) for c in _c]), _lagrange(nodes, 0.0, derivative=True)


_NODES = (0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0)  # a cubic
_CUBIC, _CUBIC_SLOPE0 = _interpolation(_NODES)


class VariationalRodas5P(diffrax.AbstractAdaptiveSolver):
    r"""Rodas5P on an autonomous ODE $\dot{\mathbf{x}} = \mathbf{f}(\mathbf{x})$ together
    with its variational equation $\dot{\mathbf{Y}} = \mathbf{J}(\mathbf{x}(t))\,\mathbf{Y}$,
    for the sensitivities $\mathbf{Y}(t) = \partial\mathbf{x}(t)/\partial\mathbf{x}_0$
    (the monodromy matrix of a periodic orbit) at little more than the cost of the state alone.

    The state is the pair `(x, Y)`, `x` of any shape with `n = x.size` entries and `Y` of shape
    `(n, m)` (`m` tangent columns, e.g. the identity for the whole matrix). The step of `x` is
    exactly `Rodas5P`'s, and only `x` decides the step size (its error estimate; `Y`'s is zero,
    so pass a step-size controller whose `norm` looks at `x` alone, e.g.
    `norm=lambda e: optimistix.rms_norm(e[0])`). Over a step the Jacobian along the solution is
    taken as the cubic in time through its values at the step's start and end and at a third
    and two thirds of the step (at the states of the step's dense output), and the linear
    non-autonomous equation $\dot{\mathbf{Y}} = \mathbf{J}(t)\mathbf{Y}$ is advanced by the
    same Rodas5P stages, with the same matrix $\mathbf{I}/(h\gamma) - \mathbf{J}_0$ and its
    LU factors ($\mathbf{J}_0$ is this linear equation's exact Jacobian, so the method keeps
    its order on it) and the cubic's time derivative at the start. The only error beyond the
    state's own is the cubic's, of fourth order in the step: against forward mode through
    `Kvaerno5` at tight tolerances, the tangents agree to the solve's tolerance (measured on a
    Stuart-Landau cycle, 2e-6 at rtol 1e-6 and 7e-9 at 1e-9; a straight-line Jacobian was
    1e-3 off at 1e-9). The end Jacobian is the next step's start one, carried in the solver
    state, so a step costs three Jacobians (`Rodas5P`: one), eight right-hand sides, and,
    for the tangents, eight products and eight triangular solves with `m` columns.
    (Differentiating a Rosenbrock step exactly would need the derivative of its Jacobian,
    second derivatives of the field: `jax.jacfwd` through `Rodas5P`.)

    With a `forcing` $\mathbf{B}(\mathbf{x}) = \partial\mathbf{f}/\partial\mathbf{p}$, the
    derivative of the field in `m` parameters, the tangents obey the inhomogeneous equation
    $\dot{\mathbf{Y}} = \mathbf{J}\mathbf{Y} + \mathbf{B}$ instead, whose solution from
    $\mathbf{Y}(0) = 0$ is the sensitivity $\partial\mathbf{x}(t)/\partial\mathbf{p}$ (the
    start point held fixed). `B` is interpolated in time by the same cubic through the same
    four nodes (two more evaluations a step, the end one carried), with the same order.

    **Arguments:**

    - `term`: the `diffrax.ODETerm` of the autonomous field of `x` alone; its Jacobian is the
      field's structured one where it has one (an `ActiveFilament`'s bound `vector_field`),
      else `jax.jacfwd`. The term given to `diffrax.diffeqsolve` is only read for its
      direction of time: pass `variational_term(term)` (or `variational_term(term, forcing)`).
    - `forcing`: `None` (the homogeneous equation), or a function of `x` returning the
      `(x.size, m)` matrix `B(x)`, with `m` the number of tangent columns.
    """

    term: diffrax.ODETerm
    forcing: Callable | None = None
    term_structure: ClassVar = diffrax.AbstractTerm
    interpolation_cls: ClassVar = _RosenbrockInterpolation

    def order(self, terms):
        return 5

    def _jacobian(self, x):
        return _field_jacobian(self.term, None)(jnp.zeros((), x.dtype), x)

    def _nodes(self, x):
        """The carried values at a node: the Jacobian, and the forcing if there is one."""
        j = self._jacobian(x)
        return j if self.forcing is None else (j, self.forcing(x))

    def init(self, terms, t0, t1, y0, args):
        x0, tangents0 = _check_pair(y0)
        if self.forcing is not None:
            shape = jax.eval_shape(self.forcing, x0).shape
            if shape != tangents0.shape:
                raise ValueError(
                    f"VariationalRodas5P: the `forcing` B(x) has shape {shape}, and it must have "
                    f"the tangents' shape (x.size, m) = {tangents0.shape}."
                )
        return self._nodes(x0)

    def func(self, terms, t0, y0, args):
        x0, tangents0 = y0
        return (self.term.vf(t0, x0, args), jnp.zeros_like(tangents0))

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        del made_jump
        x0, tangents0 = y0
        j0 = solver_state if self.forcing is None else solver_state[0]
        h = terms.contr(t0, t1)
        dtype = x0.dtype
        n = x0.size
        lu = jsl.lu_factor(jnp.eye(n, dtype=dtype) / (h * _GAMMA) - j0)

        def field(y):
            return self.term.vf(t0, y, args)

        def solve(rhs):
            return jsl.lu_solve(lu, rhs.reshape(n, -1)).reshape(rhs.shape)

        x1, us = _stages(x0, field(x0), lambda i, y: field(y), solve, h, rolled=True)
        h_coef = jnp.asarray(_H, dtype)
        q_x = jnp.tensordot(h_coef, us, axes=1)
        # the Jacobian (and the forcing) along the step, a cubic in s = (t - t0) / h through
        # its values at s = 0, 1/3, 2/3, 1 (the inner two at the dense output's states), the
        # last three by one batched evaluation (traced once)
        dense = _RosenbrockInterpolation(t0, t1, x0, x1, q_x)
        points = jnp.stack([dense.evaluate(t0 + s * h) for s in _NODES[1:-1]] + [x1])
        later = jax.vmap(self._nodes)(points)
        end = jax.tree.map(lambda v: v[-1], later)
        nodes = jax.tree.map(lambda v0, v: jnp.concatenate([v0[None], v]), solver_state, later)
        if self.forcing is None:
            jacobians, forcings = nodes, None
        else:
            jacobians, forcings = nodes

        def at(weights, values):  # the cubic through the four stacked node values
            return jnp.tensordot(weights, values, axes=1)

        cubic = jnp.asarray(_CUBIC, dtype)

        def tangent_field(weights, y):  # J(s) Y (+ B(s)) with the cubics at weights
            rate = at(weights, jacobians) @ y
            return rate if forcings is None else rate + at(weights, forcings)

        f_t = tangent_field(jnp.asarray(_CUBIC_SLOPE0, dtype), tangents0) / h
        tangents1, vs = _stages(
            tangents0,
            tangent_field(cubic[0], tangents0),
            lambda i, y: tangent_field(cubic[i], y),
            solve,
            h,
            f_t,
            rolled=True,
        )
        q = (q_x, jnp.tensordot(h_coef, vs, axes=1))
        y1 = (x1, tangents1)
        y_error = (us[-1], jnp.zeros_like(tangents1))
        dense_info = dict(y0=y0, y1=y1, q=q)
        return y1, y_error, dense_info, end, diffrax.RESULTS.successful


def _check_pair(y):
    """`(x, Y)` with `x` one floating-point array and `Y` of shape `(x.size, m)`, else a
    `ValueError` naming what is wrong."""
    if not (isinstance(y, tuple) and len(y) == 2):
        raise ValueError("VariationalRodas5P's state is the pair `(x, Y)`.")
    x, tangents = y
    if not (isinstance(x, jax.Array) and jnp.issubdtype(x.dtype, jnp.floating)):
        raise ValueError("VariationalRodas5P needs the state `x` as one floating-point array.")
    if jnp.ndim(tangents) != 2 or jnp.shape(tangents)[0] != x.size:
        raise ValueError(
            f"VariationalRodas5P: the tangents `Y` must have shape (x.size, m) = ({x.size}, m); "
            f"got {jnp.shape(tangents)}."
        )
    return x, tangents


def variational_term(term, forcing=None):
    """The `diffrax.ODETerm` of the pair `(x, Y)` for `VariationalRodas5P`: the field of `x`
    and the variational field `J(x) Y` (`+ forcing(x)` with a forcing; only evaluated where
    diffrax checks shapes: `VariationalRodas5P` steps the pair itself)."""
    jac = _field_jacobian(term, None)

    def field(t, y, args):
        x, tangents = _check_pair(y)
        rate = jac(t, x) @ tangents
        return (term.vf(t, x, args), rate if forcing is None else rate + forcing(x))

    return diffrax.ODETerm(field)
