r"""Hydrodynamic kernels of spheres in an unbounded Stokes fluid (superposition approximation).

Conventions (see `CONVENTIONS.md` of the project and Laskar & Adhikari 2015, Eqs. 12-14, 21-22):

- $G_{ij}(\mathbf{x}) = \delta_{ij}/r + x_i x_j / r^3$, the Oseen tensor without $1/(8\pi\eta)$.
- Faxen operators $\mathcal{F}^l = 1 + \frac{a^2}{4l+6}\nabla^2$.
- The pair separation is always $\mathbf{x} = \mathbf{R}_n - \mathbf{R}_m$: receiving bead (or field
  point) minus source bead. $r = |\mathbf{x}|$, $\hat{\mathbf{x}} = \mathbf{x}/r$.

Every kernel is written for **one pair** and lifted to all pairs with `jax.vmap`. Each pair kernel
is finite, with finite derivatives, at every separation including $r = 0$ (the double-`where`
pattern), so `grad` and `jacfwd` never see a NaN. Self pairs are masked out of the sums. The
public functions check their arguments and then call a compiled (`jax.jit`) body: eagerly, one
compilation per shape and option; under an outer transformation, an inlined nested call.

**Overlapping beads.** For $r < 2a$ the point-multipole forms are not valid:

- the translational, rotational and coupling mobilities use the overlap-corrected
  Rotne-Prager-Yamakawa forms (Rotne & Prager 1969; Wajnryb, Mizerski, Zuk & Szymczak 2013),
  which keep the $3N\times 3N$ mobility symmetric positive definite;
- the active couplings (stresslet and degenerate quadrupole) are regularised: for $r < 2a$ the
  pair kernel is $(r/2a)\,K(2a\hat{\mathbf{x}})$, continuous at contact and vanishing when the
  beads coincide. This is a documented regularisation, not physics: self-avoidance keeps beads
  apart in practice.

Flows at field points inside a bead ($r < a$) are not fluid velocities; there a bead contributes
its rigid-body velocity ($\mathbf{F}/(6\pi\eta a)$ for a force, $\mathbf{q}$ for a motile bead,
zero for a stresslet), so that plotted fields stay finite.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ._custom_types import Matrix, Points, Positions, Scalar, Tensors, Vectors
from ._validation import check_positions, check_positive, check_same_rows

__all__ = [
    "velocity_from_forces",
    "velocity_from_torques",
    "angular_velocity_from_forces",
    "angular_velocity_from_torques",
    "velocity_from_stresslets",
    "angular_velocity_from_stresslets",
    "velocity_from_quadrupoles",
    "flow_from_forces",
    "flow_from_stresslets",
    "flow_from_quadrupoles",
    "mobility_matrix",
    "rotation_mobility_matrix",
]

#: Prefactor of the minimal active stresslet, $7a^3/6$ (paper Eqs. 21-22, CONVENTIONS).
STRESSLET_PREFACTOR = 7.0 / 6.0


# ----------------------------------------------------------------------------------------------
# Gradient-safe geometry of one pair.


def _split(x):
    """Return `(r, xh, nonzero)` for a separation `x`, safe (finite, finite grads) at `x = 0`.

    The Cartesian component is the leading axis of `x`; any trailing axes are a batch of pairs
    (the closed-form pair Jacobians use `(3, N, M)`: pair axes last, which XLA vectorises).
    """
    r2 = jnp.sum(x * x, axis=0)
    nonzero = r2 > 0.0
    r2_safe = jnp.where(nonzero, r2, 1.0)
    r = jnp.where(nonzero, jnp.sqrt(r2_safe), 0.0)
    e1 = jnp.zeros_like(x).at[0].set(1.0)
    xh = jnp.where(nonzero[None], x, e1) / jnp.sqrt(r2_safe)[None]
    return r, xh, nonzero


def _safe_r(r, lower):
    """`r` clipped below at `lower` for use inside the far-field branch of a `where`.

    This is the inner `where` of the double-`where` trick: the far-field formula is evaluated
    only at `r >= lower`, so neither its value nor its derivative can be infinite, while the
    outer `where` selects the branch that applies.
    """
    return jnp.where(r >= lower, r, lower)


# ----------------------------------------------------------------------------------------------
# Scalar coefficients of the isotropic pair tensors, A(r) I + B(r) xh xh.


def _tt_coefficients(r, a, eta, faxen):
    r"""$\mu^{TT}_{nm} = A\,\mathbf{I} + B\,\hat{\mathbf{x}}\hat{\mathbf{x}}$ (no self pair)."""
    if not faxen:
        # Oseen tensor; not positive definite for close beads (Jayaraman et al. 2012 model).
        positive = r > 0.0
        c = jnp.where(positive, 1.0 / (8.0 * jnp.pi * eta * jnp.where(positive, r, 1.0)), 0.0)
        return c, c
    far = r >= 2.0 * a
    rf = _safe_r(r, 2.0 * a)
    c = 1.0 / (8.0 * jnp.pi * eta)
    a_far = c * (1.0 / rf + 2.0 * a**2 / (3.0 * rf**3))
    b_far = c * (1.0 / rf - 2.0 * a**2 / rf**3)
    c0 = 1.0 / (6.0 * jnp.pi * eta * a)
    a_near = c0 * (1.0 - 9.0 * r / (32.0 * a))
    b_near = c0 * (3.0 * r / (32.0 * a))
    return jnp.where(far, a_far, a_near), jnp.where(far, b_far, b_near)


def _rr_coefficients(r, a, eta):
    r"""$\mu^{RR}_{nm} = C\,\mathbf{I} + D\,\hat{\mathbf{x}}\hat{\mathbf{x}}$ (no self pair)."""
    far = r >= 2.0 * a
    rf = _safe_r(r, 2.0 * a)
    c = 1.0 / (16.0 * jnp.pi * eta * rf**3)
    c0 = 1.0 / (8.0 * jnp.pi * eta * a**3)
    u = r / a
    c_near = c0 * (1.0 - 27.0 * u / 32.0 + 5.0 * u**3 / 64.0)
    d_near = c0 * (9.0 * u / 32.0 - 3.0 * u**3 / 64.0)
    return jnp.where(far, -c, c_near), jnp.where(far, 3.0 * c, d_near)


def _rt_coefficient(r, a, eta):
    r"""$\mu^{RT}_{nm}\cdot\mathbf{F} = E(r)\,\mathbf{F}\times\hat{\mathbf{x}}$ (and TR)."""
    far = r >= 2.0 * a
    rf = _safe_r(r, 2.0 * a)
    e_far = 1.0 / (8.0 * jnp.pi * eta * rf**2)
    u = r / a
    e_near = u * (1.0 - 3.0 * u / 8.0) / (16.0 * jnp.pi * eta * a**2)
    return jnp.where(far, e_far, e_near)


# ----------------------------------------------------------------------------------------------
# One-pair kernels: separation x (target minus source), one source value -> one 3-vector.


def _pair_velocity_from_force(x, f, a, eta, faxen=True):
    r, xh, _ = _split(x)
    A, B = _tt_coefficients(r, a, eta, faxen)
    return A * f + B * xh * jnp.dot(xh, f)


def _pair_angular_velocity_from_force(x, f, a, eta):
    # Omega_n = (1/2) curl of the Stokeslet flow = F x x / (8 pi eta r^3); by Onsager symmetry
    # the velocity from a torque has the same form, V_n = T x x / (8 pi eta r^3).
    r, xh, _ = _split(x)
    return _rt_coefficient(r, a, eta) * jnp.cross(f, xh)


def _pair_angular_velocity_from_torque(x, t, a, eta):
    r, xh, _ = _split(x)
    C, D = _rr_coefficients(r, a, eta)
    return C * t + D * xh * jnp.dot(xh, t)


def _ramp_inside_contact(far_fn, r, a):
    """`far_fn(r)` for `r >= 2a`, else `(r / 2a) * far_fn(2a)`: the overlap regularisation.

    `far_fn` returns the radial coefficients of an active kernel; since the angular factors
    depend on the direction only, ramping the coefficients ramps the kernel.
    """
    far = r >= 2.0 * a
    rf = _safe_r(r, 2.0 * a)
    at_contact = far_fn(2.0 * a)
    return jax.tree_util.tree_map(
        lambda f, c: jnp.where(far, f, (r / (2.0 * a)) * c), far_fn(rf), at_contact
    )


def _stresslet_coefficients(r, a, faxen):
    r"""`(rho, tau)` of the stresslet coupling $\rho(r)(\hat{x}\cdot s\cdot\hat{x})\hat{x}
    + \tau(r)\,s\cdot\hat{x}$, ramped inside contact."""

    def far(rr):
        # (7a^3/6) [3 (1 - 8a^2/(3r^2)) / r^2, (16 a^2/5) / r^4]
        c = STRESSLET_PREFACTOR * a**3
        if faxen:
            return c * 3.0 * (1.0 - 8.0 * a**2 / (3.0 * rr**2)) / rr**2, c * (
                16.0 * a**2 / 5.0
            ) / rr**4
        return c * 3.0 / rr**2, 0.0 * rr

    return _ramp_inside_contact(far, r, a)


def _pair_velocity_from_stresslet(x, s, a, faxen=True):
    r, xh, _ = _split(x)
    rho, tau = _stresslet_coefficients(r, a, faxen)
    sx = s @ xh
    return rho * jnp.dot(xh, sx) * xh + tau * sx


def _pair_angular_velocity_from_stresslet(x, s, a):
    # Omega = (1/2) curl v = (7 a^3 / 2) (s.xh) x xh / r^3; Faxen terms are curl-free.
    r, xh, _ = _split(x)
    (c,) = _ramp_inside_contact(lambda rr: (3.0 * STRESSLET_PREFACTOR * a**3 / rr**3,), r, a)
    return c * jnp.cross(s @ xh, xh)


def _quadrupole_coefficients(r, a):
    r"""`(A, B)` of the degenerate quadrupole $A\,q + B\,\hat{x}(\hat{x}\cdot q)$: the
    flow $-\frac{a^3}{4}\nabla^2 G\cdot q = \frac{a^3}{2r^3}(3\hat{x}\hat{x} - I)\cdot q$
    of a sphere swimming at $q$ (squirmer $B_1$ mode), ramped inside contact."""
    return _ramp_inside_contact(lambda rr: (-0.5 * a**3 / rr**3, 1.5 * a**3 / rr**3), r, a)


def _pair_velocity_from_quadrupole(x, q, a):
    # F^0 lap G = lap G since lap^2 G = 0: the bead velocity equals the flow at the bead centre.
    r, xh, _ = _split(x)
    A, B = _quadrupole_coefficients(r, a)
    return A * q + B * xh * jnp.dot(xh, q)


# ----------------------------------------------------------------------------------------------
# Closed-form pair Jacobians (for `jaxfil._jacobian.pair_sum_jacobian`): `(dK/dx, dK/dw)`.
# Components lead and pairs trail: `x` `(3, *B)`, the source value `(3, *B)` or `(3, 3, *B)`
# (broadcastable), results `(3, 3, *B)` and `(3, *w, *B)`. With `B = ()` this is one pair; with
# `B = (N, M)` a whole pair table, whose minor axis is the bead index rather than a Cartesian 3,
# which XLA:CPU vectorises (3-4x faster than `vmap` over pairs of the one-pair form).


def _radial(coefficients, r):
    """Values and r-derivatives of radial coefficient functions (forward mode on a scalar)."""
    return jax.jvp(coefficients, (r,), (jnp.ones_like(r),))


def _eye3(x):
    """The 3x3 identity shaped `(3, 3, 1, ..., 1)` to broadcast against `x` `(3, *B)`."""
    return jnp.eye(3, dtype=x.dtype).reshape((3, 3) + (1,) * (x.ndim - 1))


def _lead(v, k):
    """`v` with `k` leading unit axes (explicit broadcasting of per-pair scalars)."""
    return jnp.asarray(v)[(None,) * k]


def _isotropic_pair_jacobians(x, w, coefficients):
    r"""For $K = A(r)\,w + B(r)\,\hat{x}(\hat{x}\cdot w)$: $\partial K/\partial x$ and
    $\partial K/\partial w$, each `(3, 3, *B)`, in closed form."""
    r, xh, nonzero = _split(x)
    (A, B), (dA, dB) = _radial(coefficients, r)
    r_safe = jnp.where(nonzero, r, 1.0)
    xw = jnp.sum(xh * w, axis=0)
    eye = _eye3(x)
    xx = xh[:, None] * xh[None, :]
    g = (
        _lead(dA, 2) * (w[:, None] * xh[None, :])
        + _lead(dB * xw, 2) * xx
        + _lead(B / r_safe, 2)
        * (_lead(xw, 2) * (eye - xx) + xh[:, None] * (w - _lead(xw, 1) * xh)[None, :])
    )
    return g, _lead(A, 2) * eye + _lead(B, 2) * xx


def _stresslet_tangent_pair_jacobians(x, t, s0, a, faxen=True, q=None):
    r"""For the stresslet kernel $K$ of a source with $s = s_0(\mathbf{t}\mathbf{t} -
    \mathbf{I}/3)$: $\partial K/\partial x$ and $\partial K/\partial\mathbf{t}$, each
    `(3, 3, *B)`, in closed form (components leading; `t` `(3, *B)`, `s0` `(*B)`, broadcastable).

    With $c = \hat{x}\cdot\mathbf{t}$: $\partial K_i/\partial t_a = s_0[2\rho c\,\hat{x}_i
    \hat{x}_a + \tau c\,\delta_{ia} + \tau t_i\hat{x}_a]$ (the isotropic part of $s$ adds
    nothing: $\rho\,\hat{x}\cdot\mathbf{I}\cdot\hat{x}\,\hat{x} + \tau\hat{x}$ does not depend
    on $\mathbf{t}$).

    With `q` `(3_a, 3_j, *B)` (broadcastable), the second result is instead the product
    $\sum_a \partial K_i/\partial t_a\,q_{aj} = s_0[(2\rho c\,\hat{x}_i + \tau t_i)
    (\hat{x}\cdot q)_j + \tau c\,q_{ij}]$, in closed form: no `(3, 3, 3, *B)` product.
    """
    r, xh, nonzero = _split(x)
    (rho, tau), (drho, dtau) = _radial(lambda rr: _stresslet_coefficients(rr, a, faxen), r)
    r_safe = jnp.where(nonzero, r, 1.0)
    c = jnp.sum(xh * t, axis=0)
    eye = _eye3(x)
    xx = xh[:, None] * xh[None, :]
    # s . xh = s0 (c t - xh / 3); sigma = xh . s . xh = s0 (c^2 - 1/3)
    u = _lead(s0, 1) * (_lead(c, 1) * t - xh / 3.0)
    sigma = s0 * (c * c - 1.0 / 3.0)
    ux = u[:, None] * xh[None, :]
    s = _lead(s0, 2) * (t[:, None] * t[None, :] - eye / 3.0)
    g = (
        _lead(drho * sigma, 2) * xx
        + _lead(rho / r_safe, 2)
        * (2.0 * xh[:, None] * (u - _lead(sigma, 1) * xh)[None, :] + _lead(sigma, 2) * (eye - xx))
        + _lead(dtau, 2) * ux
        + _lead(tau / r_safe, 2) * (s - ux)
    )
    if q is not None:
        xq = jnp.sum(xh[:, None] * q, axis=0)  # (x . q)_j
        lhs = _lead(2.0 * rho * c, 1) * xh + _lead(tau, 1) * t
        return g, _lead(s0, 2) * (lhs[:, None] * xq[None, :] + _lead(tau * c, 2) * q)
    k_t = _lead(s0, 2) * (
        _lead(2.0 * rho * c, 2) * xx
        + _lead(tau * c, 2) * eye
        + _lead(tau, 2) * (t[:, None] * xh[None, :])
    )
    return g, k_t


def _force_pair_jacobians(x, f, a, eta, faxen=True):
    return _isotropic_pair_jacobians(x, f, lambda rr: _tt_coefficients(rr, a, eta, faxen))


def _quadrupole_pair_jacobians(x, q, a):
    return _isotropic_pair_jacobians(x, q, lambda rr: _quadrupole_coefficients(rr, a))


# Flows at field points: the source bead's Faxen operator only.


def _inside(r, a):
    return r < a


def _pair_flow_from_force(x, f, a, eta):
    # v = (1/(8 pi eta)) F^0 G . F
    #   = (1/(8 pi eta)) [(I + xh xh)/r + (a^2/(3 r^3)) (I - 3 xh xh)] . F
    r, xh, _ = _split(x)
    rf = _safe_r(r, a)
    c = 1.0 / (8.0 * jnp.pi * eta)
    A = c * (1.0 / rf + a**2 / (3.0 * rf**3))
    B = c * (1.0 / rf - a**2 / rf**3)
    outside = A * f + B * xh * jnp.dot(xh, f)
    return jnp.where(_inside(r, a), f / (6.0 * jnp.pi * eta * a), outside)


def _pair_flow_from_stresslet(x, s, a):
    # v = (7a^3/6) [3 (1 - a^2/r^2) (xh.s.xh) xh / r^2 + (6 a^2/5) (s.xh) / r^4]
    r, xh, _ = _split(x)
    rf = _safe_r(r, a)
    sx = s @ xh
    xsx = jnp.dot(xh, sx)
    outside = (
        STRESSLET_PREFACTOR
        * a**3
        * (3.0 * (1.0 - a**2 / rf**2) * xsx * xh / rf**2 + (6.0 * a**2 / 5.0) * sx / rf**4)
    )
    return jnp.where(_inside(r, a), jnp.zeros_like(outside), outside)


def _pair_flow_from_quadrupole(x, q, a):
    r, xh, _ = _split(x)
    rf = _safe_r(r, a)
    outside = 0.5 * a**3 * (3.0 * xh * jnp.dot(xh, q) - q) / rf**3
    return jnp.where(_inside(r, a), q, outside)


# ----------------------------------------------------------------------------------------------
# Lifting one-pair kernels to sums over sources.


#: Default number of target rows per block of a blocked pair sum.
DEFAULT_BLOCK_SIZE = 256
#: With `block_size=None`, pair sums with more targets than this are blocked automatically.
AUTO_BLOCK_THRESHOLD = 256
#: With `block_size=None`, the two hot sums (`velocity_from_forces`, `velocity_from_stresslets`)
#: with more targets than this, and at most `AUTO_BLOCK_THRESHOLD`, are evaluated as one block in
#: the moment form. Measured in one compiled loop on one core (2026-12-24, `jax` 0.10): the
#: moment form is as fast as the direct form at 8-12 beads, 1.5x faster at 16, 4x at 48-64
#: (forces 27 against 118 us, stresslets 27 against 182 us at N = 64: the direct form's pair
#: tables outgrow the cache) and 4-7x at 96-128; slower only below 8 beads.
MOMENT_FORM_THRESHOLD = 12


def _direct_pair_sum(kernel, target_index, targets, sources, values, exclude_self):
    """The all-pairs form: one vmap over targets, one over sources, one sum per target."""
    source_index = jnp.arange(sources.shape[0])

    def one_target(p, y):
        def one_pair(m, x_m, v_m):
            k = kernel(y - x_m, v_m)
            if exclude_self:
                k = jnp.where(p == m, jnp.zeros_like(k), k)
            return k

        contributions = jax.vmap(one_pair)(source_index, sources, values)
        return jnp.sum(contributions, axis=0)

    return jax.vmap(one_target)(target_index, targets)


# Block kernels in "moment" form, for the blocked path of the two hot sums.
#
# XLA:CPU does not fuse a reduction with the elementwise work that produces its operand, so the
# direct form materialises several (P, M) or (P, M, 3) arrays per sum and is bound by memory
# traffic (and page faults on fresh buffers). The moment form writes two (B, M) scalar arrays
# per block and does every reduction over sources as a matrix product, using
# $\sum_m w_{nm}\,\mathbf{x}_{nm} = \mathbf{y}_n\sum_m w_{nm} - \sum_m w_{nm}\mathbf{R}_m$
# with coordinates taken relative to the block's centroid. The cancellation in that difference
# costs a factor of at most $1 + 2\rho_B/r$ in round-off ($\rho_B$ the block's radius, $r$ the
# pair distance), i.e. a few ulps for blocks of consecutive beads; tests check 1e-12.


def _block_geometry(index, y, r, exclude_self):
    """Separations and masks of a block: `(yc, rc, dx, dy, dz, r2, self_pair)`, centred."""
    centre = jax.lax.stop_gradient(jnp.mean(y, axis=0, keepdims=True))  # result independent of it
    yc = y - centre
    rc = r - centre
    dx = yc[:, 0:1] - rc[None, :, 0]
    dy = yc[:, 1:2] - rc[None, :, 1]
    dz = yc[:, 2:3] - rc[None, :, 2]
    r2 = dx * dx + dy * dy + dz * dz
    if exclude_self:
        self_pair = index[:, None] == jnp.arange(r.shape[0])[None, :]
    else:
        self_pair = jnp.zeros(r2.shape, bool)
    return yc, rc, dx, dy, dz, r2, self_pair


def _weighted_separations(w, yc, rc):
    r"""$\sum_m w_{nm}(\mathbf{y}_n - \mathbf{R}_m)$ for a `(B, M)` weight, one matrix product."""
    moments = w @ jnp.concatenate([jnp.ones_like(rc[:, :1]), rc], axis=1)  # (B, 4)
    return yc * moments[:, :1] - moments[:, 1:]


def _force_block(index, y, r, F, *, a, eta, faxen):
    r"""One block of $\sum_{m\ne n}\mu^{TT}_{nm}\cdot\mathbf{F}_m$ in moment form:
    $A\,\mathbf{F} + (B/r^2)\,\mathbf{x}(\mathbf{x}\cdot\mathbf{F})$."""
    yc, rc, dx, dy, dz, r2, self_pair = _block_geometry(index, y, r, True)
    nonzero = r2 > 0.0
    r2s = jnp.where(nonzero, r2, 1.0)
    # sqrt(1/r2), not 1/sqrt(r2): XLA:CPU rewrites the latter to an f64 rsqrt that is 4x
    # slower than a divide and a sqrt. One materialised (B, M) array; the rest is fused.
    inv_r = jnp.sqrt(1.0 / r2s)
    inv_r2 = inv_r * inv_r
    c = 1.0 / (8.0 * jnp.pi * eta)
    if faxen:
        far = r2 >= 4.0 * a * a
        c0 = 1.0 / (6.0 * jnp.pi * eta * a)
        dist = jnp.where(nonzero, r2s * inv_r, 0.0)
        A = jnp.where(
            far,
            c * inv_r * (1.0 + (2.0 * a * a / 3.0) * inv_r2),
            c0 * (1.0 - 9.0 * dist / (32.0 * a)),
        )
        B = jnp.where(
            far, c * inv_r * inv_r2 * (1.0 - 2.0 * a * a * inv_r2), c0 * 3.0 * inv_r / (32.0 * a)
        )
    else:
        A = jnp.where(nonzero, c * inv_r, 0.0)
        B = c * inv_r * inv_r2
    A = jnp.where(self_pair, 0.0, A)
    B = jnp.where(self_pair | ~nonzero, 0.0, B)
    w = B * (dx * F[None, :, 0] + dy * F[None, :, 1] + dz * F[None, :, 2])
    return A @ F + _weighted_separations(w, yc, rc)


def _stresslet_block(index, y, r, s, *, a, faxen):
    r"""One block of the stresslet sum in moment form:
    $(\rho/r^3)(\mathbf{x}\cdot\mathbf{s}\cdot\mathbf{x})\mathbf{x} + (\tau/r)\,\mathbf{s}\cdot
    \mathbf{x}$, with the same $\rho$, $\tau$ (and contact ramp) as the pair kernel."""
    yc, rc, dx, dy, dz, r2, self_pair = _block_geometry(index, y, r, True)
    nonzero = r2 > 0.0
    r2s = jnp.where(nonzero, r2, 1.0)
    # sqrt(1/r2), not 1/sqrt(r2): XLA:CPU rewrites the latter to an f64 rsqrt that is 4x
    # slower than a divide and a sqrt. One materialised (B, M) array; the rest is fused.
    inv_r = jnp.sqrt(1.0 / r2s)
    inv_r2 = inv_r * inv_r
    far = r2 >= 4.0 * a * a
    rho_c, tau_c = _stresslet_coefficients(2.0 * a, a, faxen)  # at contact, for the ramp
    ramp = 1.0 / (2.0 * a)
    cs = STRESSLET_PREFACTOR * a**3
    inv_r5 = inv_r * inv_r2 * inv_r2
    if faxen:
        P = jnp.where(
            far, 3.0 * cs * (1.0 - (8.0 * a * a / 3.0) * inv_r2) * inv_r5, rho_c * ramp * inv_r2
        )
        Q = jnp.where(far, cs * (16.0 * a * a / 5.0) * inv_r5, tau_c * ramp)
        Q = jnp.where(self_pair, 0.0, Q)
    else:
        P = jnp.where(far, 3.0 * cs * inv_r5, rho_c * ramp * inv_r2)
        Q = None
    P = jnp.where(self_pair | ~nonzero, 0.0, P)
    sym = s + jnp.swapaxes(s, 1, 2)
    xsx = (
        s[None, :, 0, 0] * dx * dx
        + s[None, :, 1, 1] * dy * dy
        + s[None, :, 2, 2] * dz * dz
        + sym[None, :, 0, 1] * dx * dy
        + sym[None, :, 0, 2] * dx * dz
        + sym[None, :, 1, 2] * dy * dz
    )
    out = _weighted_separations(P * xsx, yc, rc)
    if Q is not None:
        # sum_m Q s_m (y - R_m) = (sum_m Q s_m) y - sum_m Q s_m R_m, one product for both
        m = s.shape[0]
        sr = jnp.einsum("mij,mj->mi", s, rc)
        moments = Q @ jnp.concatenate([s.reshape(m, 9), sr], axis=1)  # (B, 12)
        out = out + jnp.einsum("bij,bj->bi", moments[:, :9].reshape(-1, 3, 3), yc)
        out = out - moments[:, 9:]
    return out


def resolve_block_size(block_size, n_targets: int) -> int | None:
    """The block size a pair sum over `n_targets` targets uses: `None` means the direct form.

    **Arguments:**

    - `block_size`: `None` (automatic: direct up to `AUTO_BLOCK_THRESHOLD` targets, blocks of
      `DEFAULT_BLOCK_SIZE` rows above), `0` (always direct), or a positive int (always blocked;
      a block larger than the number of targets is cut down to one block of all of them).
    - `n_targets`: number of targets (rows) of the sum.

    **Raises:** `ValueError` naming `block_size` if it is not `None` or an int >= 0.
    """
    if block_size is None:
        return DEFAULT_BLOCK_SIZE if n_targets > AUTO_BLOCK_THRESHOLD else None
    if isinstance(block_size, bool) or not isinstance(block_size, (int, np.integer)):
        raise ValueError(f"`block_size` must be None or an int >= 0; got {block_size!r}.")
    if block_size < 0:
        raise ValueError(f"`block_size` must be None or an int >= 0; got {block_size!r}.")
    if block_size == 0:
        return None
    return min(int(block_size), max(n_targets, 1))


def pair_sum(
    kernel, targets, sources, values, *, exclude_self: bool, block_size=None, block_kernel=None
):
    r"""$\sum_m K(\mathbf{y}_p - \mathbf{R}_m, v_m)$ for every target $\mathbf{y}_p$.

    Two evaluation orders, equal to round-off:

    - direct: all `P x M` pairs in one vectorised expression (XLA may materialise
      `(P, M, 3)`-sized intermediates, and reverse-mode AD stores them);
    - blocked: `jax.lax.map` over blocks of `block_size` target rows (the last block padded),
      each block a direct sum over all sources, wrapped in `jax.checkpoint` so that reverse-mode
      AD stores only the block inputs and recomputes the pairs. Memory is
      $O(\text{block\_size}\times M)$ instead of $O(PM)$, forward and backward.

    **Arguments:**

    - `kernel`: `kernel(x, v) -> (3,)`, a one-pair kernel, finite at `x = 0`.
    - `targets`: `(P, 3)` receiving points.
    - `sources`: `(M, 3)` source positions.
    - `values`: source values, leading axis `M` (e.g. `(M, 3)` forces, `(M, 3, 3)` stresslets).
    - `exclude_self`: drop the pairs with equal indices (`targets` are then the `sources`).
    - `block_size`: target rows per block; see `resolve_block_size` (`None`: automatic).
    - `block_kernel`: optional `block_kernel(index (B,), y (B, 3), sources, values) -> (B, 3)`,
      a faster formulation of one block of the same sum (`index` are the target indices, for
      `exclude_self`); by default each block is the direct form of `kernel`. With
      `block_size=None` and more than `MOMENT_FORM_THRESHOLD` targets, it also replaces the
      direct form below `AUTO_BLOCK_THRESHOLD` (as one block).

    **Returns:** `(P, 3)`.
    """
    n_targets = targets.shape[0]
    block = resolve_block_size(block_size, n_targets)
    if block is None and block_size is None and block_kernel is not None:
        if n_targets > MOMENT_FORM_THRESHOLD:
            block = n_targets  # one block in the faster formulation
    target_index = jnp.arange(n_targets)
    if block is None:
        return _direct_pair_sum(kernel, target_index, targets, sources, values, exclude_self)
    if block == n_targets:  # one block: no loop, no padding
        if block_kernel is not None:
            return block_kernel(target_index, targets, sources, values)
        return _direct_pair_sum(kernel, target_index, targets, sources, values, exclude_self)
    n_blocks = -(-n_targets // block)
    pad = n_blocks * block - n_targets
    # Padded rows repeat target 0 (finite kernels) with an index that matches no source; they
    # are dropped from the result.
    padded_targets = jnp.concatenate([targets, jnp.broadcast_to(targets[:1], (pad, 3))])
    padded_index = jnp.arange(n_blocks * block)

    @jax.checkpoint
    def one_block(args):
        index, y = args
        if block_kernel is not None:
            return block_kernel(index, y, sources, values)
        return _direct_pair_sum(kernel, index, y, sources, values, exclude_self)

    out = jax.lax.map(
        one_block,
        (padded_index.reshape(n_blocks, block), padded_targets.reshape(n_blocks, block, 3)),
    )
    return out.reshape(n_blocks * block, 3)[:n_targets]


def _check_common(r, a, eta=None):
    check_positions("r", r)
    check_positive("a", a)
    if eta is not None:
        check_positive("eta", eta)


# ----------------------------------------------------------------------------------------------
# Public bead-velocity functions.


def velocity_from_forces(
    r: Positions,
    F: Vectors,
    a: Scalar,
    eta: Scalar,
    *,
    faxen: bool = True,
    block_size: int | None = None,
) -> Vectors:
    r"""Bead velocities from bead forces, $\mathbf{V}_n = \sum_m \mu^{TT}_{nm}\cdot\mathbf{F}_m$.

    Rotne-Prager-Yamakawa mobility (paper Eq. 12a), self term $\mathbf{I}/(6\pi\eta a)$ included:
    $\mu^{TT}_{nm} = \frac{1}{8\pi\eta}\mathcal{F}^0\mathcal{F}^0\mathbf{G}
    = \frac{1}{8\pi\eta}\left[\frac{\mathbf{I}+\hat{\mathbf{x}}\hat{\mathbf{x}}}{r}
    + \frac{2a^2}{3r^3}(\mathbf{I}-3\hat{\mathbf{x}}\hat{\mathbf{x}})\right]$ for $r \ge 2a$,
    the overlap-corrected form for $r < 2a$.

    **Arguments:**

    - `r`: bead positions, `(N, 3)` (length).
    - `F`: forces on the beads, `(N, 3)` (force).
    - `a`: bead radius (length), > 0.
    - `eta`: fluid viscosity (force time / length^2), > 0.
    - `faxen`: keep the Faxen corrections. `False` gives the Oseen tensor for $m\ne n$ (the
      model of Jayaraman et al. 2012; not positive definite for close beads).
    - `block_size`: `None` (default) evaluates all pairs at once, in the direct form up to
      `MOMENT_FORM_THRESHOLD` (12) beads and as one block up to `AUTO_BLOCK_THRESHOLD` (256),
      and in blocks of `DEFAULT_BLOCK_SIZE` rows above; a positive int forces blocks of that
      many rows; `0` forces the direct form. Blocks use a faster "moment" formulation (every
      reduction over sources is a matrix product) with memory $O(\text{block}\times N)$, also
      under `jax.grad`; results agree with the direct form to round-off.

    **Returns:** velocities `(N, 3)` (length / time).
    """
    _check_common(r, a, eta)
    check_same_rows("F", F, "r", r, (3,))
    return _velocity_from_forces(r, F, a, eta, faxen, block_size)


@functools.partial(jax.jit, static_argnames=("faxen", "block_size"))
def _velocity_from_forces(r, F, a, eta, faxen, block_size):
    kernel = functools.partial(_pair_velocity_from_force, a=a, eta=eta, faxen=faxen)
    block_kernel = functools.partial(_force_block, a=a, eta=eta, faxen=faxen)
    pairs = pair_sum(
        kernel, r, r, F, exclude_self=True, block_size=block_size, block_kernel=block_kernel
    )
    return F / (6.0 * jnp.pi * eta * a) + pairs


def velocity_from_torques(r: Positions, T: Vectors, a: Scalar, eta: Scalar) -> Vectors:
    r"""Bead velocities from bead torques, $\mathbf{V}_n = \sum_m \mu^{TR}_{nm}\cdot\mathbf{T}_m$.

    $\mu^{TR}_{nm}\cdot\mathbf{T} = \mathbf{T}\times\mathbf{x}/(8\pi\eta r^3)$ for $r\ge 2a$
    (paper Eq. 12b; Faxen terms vanish), overlap-corrected below contact; no self term.

    **Arguments:** `r` `(N, 3)` positions; `T` `(N, 3)` torques (force length); `a` radius;
    `eta` viscosity.

    **Returns:** velocities `(N, 3)`.
    """
    _check_common(r, a, eta)
    check_same_rows("T", T, "r", r, (3,))
    return _velocity_from_torques(r, T, a, eta)


@jax.jit
def _velocity_from_torques(r, T, a, eta):
    kernel = functools.partial(_pair_angular_velocity_from_force, a=a, eta=eta)
    return pair_sum(kernel, r, r, T, exclude_self=True)


def angular_velocity_from_forces(r: Positions, F: Vectors, a: Scalar, eta: Scalar) -> Vectors:
    r"""Bead angular velocities from bead forces, $\mathbf{\Omega}_n = \sum_m \mu^{RT}_{nm}\cdot
    \mathbf{F}_m$.

    $\mu^{RT}_{nm}\cdot\mathbf{F} = \tfrac12\nabla\times(\mathcal{F}^0\mathbf{G}\cdot\mathbf{F})
    /(8\pi\eta) = \mathbf{F}\times\mathbf{x}/(8\pi\eta r^3)$ for $r \ge 2a$ (paper Eq. 12c),
    overlap-corrected below contact; no self term.

    **Arguments:** `r` `(N, 3)` positions; `F` `(N, 3)` forces; `a` radius; `eta` viscosity.

    **Returns:** angular velocities `(N, 3)` (1 / time).
    """
    _check_common(r, a, eta)
    check_same_rows("F", F, "r", r, (3,))
    return _angular_velocity_from_forces(r, F, a, eta)


@jax.jit
def _angular_velocity_from_forces(r, F, a, eta):
    kernel = functools.partial(_pair_angular_velocity_from_force, a=a, eta=eta)
    return pair_sum(kernel, r, r, F, exclude_self=True)


def angular_velocity_from_torques(r: Positions, T: Vectors, a: Scalar, eta: Scalar) -> Vectors:
    r"""Bead angular velocities from bead torques, $\mathbf{\Omega}_n = \sum_m \mu^{RR}_{nm}\cdot
    \mathbf{T}_m$.

    Self term $\mathbf{I}/(8\pi\eta a^3)$; for $r\ge 2a$,
    $\mu^{RR}_{nm} = -(\mathbf{I}-3\hat{\mathbf{x}}\hat{\mathbf{x}})/(16\pi\eta r^3)$ (paper
    Eq. 12d), overlap-corrected below contact.

    **Arguments:** `r` `(N, 3)` positions; `T` `(N, 3)` torques; `a` radius; `eta` viscosity.

    **Returns:** angular velocities `(N, 3)` (1 / time).
    """
    _check_common(r, a, eta)
    check_same_rows("T", T, "r", r, (3,))
    return _angular_velocity_from_torques(r, T, a, eta)


@jax.jit
def _angular_velocity_from_torques(r, T, a, eta):
    kernel = functools.partial(_pair_angular_velocity_from_torque, a=a, eta=eta)
    return T / (8.0 * jnp.pi * eta * a**3) + pair_sum(kernel, r, r, T, exclude_self=True)


def _check_stresslets(s, r):
    check_same_rows("s", s, "r", r, (3, 3))


def velocity_from_stresslets(
    r: Positions, s: Tensors, a: Scalar, *, faxen: bool = True, block_size: int | None = None
) -> Vectors:
    r"""Bead velocities from the active stresslets of the other beads (paper Eqs. 14, 21).

    $\mathbf{V}_n = -\frac{7a^3}{6}\sum_{m\ne n}\mathcal{F}^0\mathcal{F}^1\nabla_{\mathbf{x}}
    \mathbf{G}(\mathbf{x}):\mathbf{s}_m = \frac{7a^3}{6}\sum_{m\ne n}\left[3\left(1-\frac{8a^2}
    {3r^2}\right)\frac{(\hat{\mathbf{x}}\cdot\mathbf{s}_m\cdot\hat{\mathbf{x}})\hat{\mathbf{x}}}
    {r^2} + \frac{16a^2}{5}\frac{\mathbf{s}_m\cdot\hat{\mathbf{x}}}{r^4}\right]$,
    $\mathbf{x} = \mathbf{R}_n - \mathbf{R}_m$.

    Physical sign: for $\mathbf{s} = s_0(\mathbf{t}\mathbf{t} - \mathbf{I}/3)$, $s_0 > 0$
    (extensile) pushes two coaxial beads apart. A bead's own stresslet does not move it. The
    prefactor $7a^3/6$ is the paper's; note that the exact flow of an isolated sphere with slip
    $\mathbf{s}\cdot\boldsymbol{\rho}$ would have $5a^3/6$, so $s_0$ here is $7/5$ of that slip
    amplitude.

    **Arguments:**

    - `r`: bead positions `(N, 3)` (length).
    - `s`: symmetric traceless velocity-gradient coefficients `(N, 3, 3)` (1 / time).
    - `a`: bead radius (length).
    - `faxen`: keep the Faxen corrections (`False`: Jayaraman et al. 2012).
    - `block_size`: as in `velocity_from_forces`.

    **Returns:** velocities `(N, 3)` (length / time).
    """
    check_positions("r", r)
    check_positive("a", a)
    _check_stresslets(s, r)
    return _velocity_from_stresslets(r, s, a, faxen, block_size)


@functools.partial(jax.jit, static_argnames=("faxen", "block_size"))
def _velocity_from_stresslets(r, s, a, faxen, block_size):
    kernel = functools.partial(_pair_velocity_from_stresslet, a=a, faxen=faxen)
    block_kernel = functools.partial(_stresslet_block, a=a, faxen=faxen)
    return pair_sum(
        kernel, r, r, s, exclude_self=True, block_size=block_size, block_kernel=block_kernel
    )


def angular_velocity_from_stresslets(r: Positions, s: Tensors, a: Scalar) -> Vectors:
    r"""Bead angular velocities from the stresslets of the other beads, half the vorticity.

    $\mathbf{\Omega}_n = \frac{7a^3}{2}\sum_{m\ne n}(\mathbf{s}_m\cdot\hat{\mathbf{x}})
    \times\hat{\mathbf{x}}/r^3$ (paper Eq. 14b; the Faxen terms are curl-free).

    **Arguments:** `r` `(N, 3)` positions; `s` `(N, 3, 3)` stresslets (1 / time); `a` radius.

    **Returns:** angular velocities `(N, 3)` (1 / time).
    """
    check_positions("r", r)
    check_positive("a", a)
    _check_stresslets(s, r)
    return _angular_velocity_from_stresslets(r, s, a)


@jax.jit
def _angular_velocity_from_stresslets(r, s, a):
    kernel = functools.partial(_pair_angular_velocity_from_stresslet, a=a)
    return pair_sum(kernel, r, r, s, exclude_self=True)


def velocity_from_quadrupoles(r: Positions, q: Vectors, a: Scalar) -> Vectors:
    r"""Bead velocities from the degenerate quadrupoles of the other (motile) beads.

    A bead self-propelling with velocity $\mathbf{q}$ (squirmer $B_1$ mode, paper Fig. 1c) makes
    the flow $-\frac{a^3}{4}\nabla^2\mathbf{G}\cdot\mathbf{q} = \frac{a^3}{2r^3}(3\hat{\mathbf{x}}
    \hat{\mathbf{x}} - \mathbf{I})\cdot\mathbf{q}$; $\mathcal{F}^0$ leaves it unchanged, so
    $\mathbf{V}_n = \sum_{m\ne n}\frac{a^3}{2r^3}(3\hat{\mathbf{x}}\hat{\mathbf{x}}-\mathbf{I})
    \cdot\mathbf{q}_m$. The self-propulsion $\mathbf{V}^a_n = \mathbf{q}_n$ itself is **not**
    included: the model adds it.

    **Arguments:** `r` `(N, 3)` positions; `q` `(N, 3)` swimming velocities (length / time);
    `a` radius.

    **Returns:** velocities `(N, 3)` (length / time).
    """
    check_positions("r", r)
    check_positive("a", a)
    check_same_rows("q", q, "r", r, (3,))
    return _velocity_from_quadrupoles(r, q, a)


@jax.jit
def _velocity_from_quadrupoles(r, q, a):
    kernel = functools.partial(_pair_velocity_from_quadrupole, a=a)
    return pair_sum(kernel, r, r, q, exclude_self=True)


# ----------------------------------------------------------------------------------------------
# Flows at field points.


def _check_flow(points, r, a):
    check_positions("points", points)
    check_positions("r", r)
    check_positive("a", a)


def flow_from_forces(
    points: Points,
    r: Positions,
    F: Vectors,
    a: Scalar,
    eta: Scalar,
    *,
    block_size: int | None = None,
) -> Points:
    r"""Fluid velocity at field points from forces on spheres, $\frac{1}{8\pi\eta}\sum_m
    \mathcal{F}^0\mathbf{G}(\mathbf{y}-\mathbf{R}_m)\cdot\mathbf{F}_m$ (paper Eq. 22, Fig. 1a).

    **Arguments:** `points` `(P, 3)` field points; `r` `(N, 3)` sphere centres; `F` `(N, 3)`
    forces; `a` radius; `eta` viscosity. Points inside a sphere get that sphere's rigid-body
    velocity $\mathbf{F}/(6\pi\eta a)$ as its contribution.
    `block_size`: field points per block (`None`: direct up to `AUTO_BLOCK_THRESHOLD` points,
    blocks of `DEFAULT_BLOCK_SIZE` above; `0`: direct), memory $O(\text{block}\times N)$.

    **Returns:** fluid velocities `(P, 3)` (length / time).
    """
    _check_flow(points, r, a)
    check_positive("eta", eta)
    check_same_rows("F", F, "r", r, (3,))
    return _flow_from_forces(points, r, F, a, eta, block_size)


@functools.partial(jax.jit, static_argnames=("block_size",))
def _flow_from_forces(points, r, F, a, eta, block_size):
    kernel = functools.partial(_pair_flow_from_force, a=a, eta=eta)
    return pair_sum(kernel, points, r, F, exclude_self=False, block_size=block_size)


def flow_from_stresslets(
    points: Points, r: Positions, s: Tensors, a: Scalar, *, block_size: int | None = None
) -> Points:
    r"""Fluid velocity at field points from active stresslets (paper Eq. 22, Fig. 1b).

    $\mathbf{v}(\mathbf{y}) = -\frac{7a^3}{6}\sum_m\mathcal{F}^1\nabla_{\mathbf{x}}\mathbf{G}(
    \mathbf{x}):\mathbf{s}_m = \frac{7a^3}{6}\sum_m\left[3\left(1-\frac{a^2}{r^2}\right)
    \frac{(\hat{\mathbf{x}}\cdot\mathbf{s}_m\cdot\hat{\mathbf{x}})\hat{\mathbf{x}}}{r^2}
    + \frac{6a^2}{5}\frac{\mathbf{s}_m\cdot\hat{\mathbf{x}}}{r^4}\right]$,
    $\mathbf{x} = \mathbf{y} - \mathbf{R}_m$. Points inside a sphere get no contribution from it.

    **Arguments:** `points` `(P, 3)`; `r` `(N, 3)`; `s` `(N, 3, 3)` (1 / time); `a` radius;
    `block_size`: field points per block (`None`: direct up to `AUTO_BLOCK_THRESHOLD` points,
    blocks of `DEFAULT_BLOCK_SIZE` above; `0`: direct), memory $O(\text{block}\times N)$.

    **Returns:** fluid velocities `(P, 3)` (length / time).
    """
    _check_flow(points, r, a)
    _check_stresslets(s, r)
    return _flow_from_stresslets(points, r, s, a, block_size)


@functools.partial(jax.jit, static_argnames=("block_size",))
def _flow_from_stresslets(points, r, s, a, block_size):
    kernel = functools.partial(_pair_flow_from_stresslet, a=a)
    return pair_sum(kernel, points, r, s, exclude_self=False, block_size=block_size)


def flow_from_quadrupoles(
    points: Points, r: Positions, q: Vectors, a: Scalar, *, block_size: int | None = None
) -> Points:
    r"""Fluid velocity at field points from motile spheres' degenerate quadrupoles (Fig. 1c).

    $\mathbf{v}(\mathbf{y}) = \sum_m \frac{a^3}{2r^3}(3\hat{\mathbf{x}}\hat{\mathbf{x}}
    - \mathbf{I})\cdot\mathbf{q}_m$, `q` the swimming velocity of each sphere. Points inside a
    sphere get its swimming velocity $\mathbf{q}_m$.

    **Arguments:** `points` `(P, 3)`; `r` `(N, 3)`; `q` `(N, 3)` (length / time); `a` radius;
    `block_size`: field points per block (`None`: direct up to `AUTO_BLOCK_THRESHOLD` points,
    blocks of `DEFAULT_BLOCK_SIZE` above; `0`: direct), memory $O(\text{block}\times N)$.

    **Returns:** fluid velocities `(P, 3)` (length / time).
    """
    _check_flow(points, r, a)
    check_same_rows("q", q, "r", r, (3,))
    return _flow_from_quadrupoles(points, r, q, a, block_size)


@functools.partial(jax.jit, static_argnames=("block_size",))
def _flow_from_quadrupoles(points, r, q, a, block_size):
    kernel = functools.partial(_pair_flow_from_quadrupole, a=a)
    return pair_sum(kernel, points, r, q, exclude_self=False, block_size=block_size)


# ----------------------------------------------------------------------------------------------
# Dense mobility matrices.


def _dense(pair_block, self_block, r):
    n = r.shape[0]
    idx = jnp.arange(n)

    def row(i, x_i):
        def col(j, x_j):
            return jnp.where(i == j, self_block, pair_block(x_i - x_j))

        return jax.vmap(col)(idx, r)

    blocks = jax.vmap(row)(idx, r)  # (N, N, 3, 3)
    return blocks.transpose(0, 2, 1, 3).reshape(3 * n, 3 * n)


def _pair_velocity_tensor(x, a, eta, faxen=True):
    r"""The `(3, 3)` block $\mu^{TT}_{nm}$ of one pair."""
    rr, xh, _ = _split(x)
    A, B = _tt_coefficients(rr, a, eta, faxen)
    return A * jnp.eye(3) + B * jnp.outer(xh, xh)


def mobility_matrix(r: Positions, a: Scalar, eta: Scalar) -> Matrix:
    r"""The dense translational mobility $\mu^{TT}$, shape `(3N, 3N)`.

    Bead-major ordering: row `3 n + i` is component `i` of bead `n`, so that
    `mobility_matrix(r, a, eta) @ F.reshape(-1) == velocity_from_forces(r, F, a, eta).reshape(-1)`.
    Overlap-corrected Rotne-Prager-Yamakawa: symmetric positive definite for every
    configuration of equal spheres, overlapping or not, as Cholesky factorisation needs.

    **Arguments:** `r` `(N, 3)` positions; `a` radius; `eta` viscosity.

    **Returns:** `(3N, 3N)` (length / (force time)).
    """
    _check_common(r, a, eta)
    return _mobility_matrix(r, a, eta)


@jax.jit
def _mobility_matrix(r, a, eta):
    block = functools.partial(_pair_velocity_tensor, a=a, eta=eta)
    return _dense(block, jnp.eye(3) / (6.0 * jnp.pi * eta * a), r)


def rotation_mobility_matrix(r: Positions, a: Scalar, eta: Scalar) -> Matrix:
    r"""The dense translation-rotation mobility $\begin{pmatrix}\mu^{TT} & \mu^{TR}\\ \mu^{RT} &
    \mu^{RR}\end{pmatrix}$, shape `(6N, 6N)`, first the `3N` translations then the `3N` rotations,
    each bead-major. Symmetric positive definite (overlap-corrected RPY).

    **Arguments:** `r` `(N, 3)` positions; `a` radius; `eta` viscosity.

    **Returns:** `(6N, 6N)`.
    """
    _check_common(r, a, eta)
    return _rotation_mobility_matrix(r, a, eta)


@jax.jit
def _rotation_mobility_matrix(r, a, eta):

    def rt_block(x):
        rr, xh, _ = _split(x)
        # The matrix M with M @ F = e F x xh = -e [xh]_x @ F.
        e = _rt_coefficient(rr, a, eta)
        return -e * _cross_matrix(xh)

    def rr_block(x):
        rr, xh, _ = _split(x)
        C, D = _rr_coefficients(rr, a, eta)
        return C * jnp.eye(3) + D * jnp.outer(xh, xh)

    tt = _mobility_matrix(r, a, eta)
    rt = _dense(rt_block, jnp.zeros((3, 3)), r)
    rot = _dense(rr_block, jnp.eye(3) / (8.0 * jnp.pi * eta * a**3), r)
    return jnp.block([[tt, rt.T], [rt, rot]])


def _cross_matrix(v):
    """The matrix `[v]_x` with `[v]_x @ w == cross(v, w)`."""
    return jnp.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
