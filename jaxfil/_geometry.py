r"""Discrete filament geometry: bonds, tangents, curvature, Frenet frames and initial shapes.

A filament is a chain of beads $\mathbf{R}_1,\dots,\mathbf{R}_N$, positions of shape `(N, 3)`,
with bonds $\mathbf{b}_n = \mathbf{R}_{n+1} - \mathbf{R}_n$. All functions are pure and
`jit`/`vmap`/`grad`-able, and safe (finite, with finite derivatives) on straight filaments; the
array functions are compiled (`jax.jit`), so that calling them eagerly costs one compilation per
shape rather than one per operation.
"""

import jax
import jax.numpy as jnp
import numpy as np

from ._custom_types import Positions, Vectors
from ._validation import check_positions, check_positive

__all__ = [
    "bonds",
    "bond_lengths",
    "tangents",
    "curvature_vectors",
    "frenet_frame",
    "active_axes",
    "straight",
    "arc",
    "helix",
]


def safe_norm(v, axis=-1, keepdims=False):
    """Euclidean norm with a finite derivative at `v = 0` (where it returns 0)."""
    n2 = jnp.sum(v * v, axis=axis, keepdims=keepdims)
    positive = n2 > 0.0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, n2, 1.0)), 0.0)


def safe_normalize(v, axis=-1):
    """`v / |v|` along `axis`, and 0 where `v = 0`, with finite derivatives everywhere."""
    n2 = jnp.sum(v * v, axis=axis, keepdims=True)
    positive = n2 > 0.0
    return jnp.where(positive, v / jnp.sqrt(jnp.where(positive, n2, 1.0)), 0.0)


def bonds(positions: Positions) -> Vectors:
    r"""Bond vectors $\mathbf{b}_n = \mathbf{R}_{n+1} - \mathbf{R}_n$, shape `(N - 1, 3)`."""
    return positions[1:] - positions[:-1]


@jax.jit
def bond_lengths(positions: Positions) -> jax.Array:
    r"""Bond lengths $|\mathbf{b}_n|$, shape `(N - 1,)` (length)."""
    return safe_norm(bonds(positions))


@jax.jit
def tangents(positions: Positions) -> Vectors:
    r"""Unit tangents at the beads, shape `(N, 3)`.

    Interior beads: $\mathbf{t}_n = (\mathbf{R}_{n+1} - \mathbf{R}_{n-1}) / |\cdot|$; end beads:
    the direction of the end bond (the choice of PyFilaments, fixed by CONVENTIONS).
    """
    return safe_normalize(_tangent_chords(positions))


def _tangent_chords(positions):
    r"""The chords `(N, 3)` whose directions are the `tangents`: end bonds at the ends,
    $\mathbf{R}_{n+1} - \mathbf{R}_{n-1}$ inside."""
    return jnp.concatenate(
        [
            positions[1:2] - positions[0:1],
            positions[2:] - positions[:-2],
            positions[-1:] - positions[-2:-1],
        ]
    )


def _tangent_jacobian(positions: Positions):
    r"""`tangents` and their exact Jacobian in factored form.

    $\mathbf{t}_m = \mathbf{d}_m/|\mathbf{d}_m|$ with $\mathbf{d}_m$ the chord of `tangents`,
    so $\partial\mathbf{t}_m/\partial\mathbf{R}_p = Q_m\,E_{mp}$ with
    $Q_m = (\mathbf{I} - \mathbf{t}_m\mathbf{t}_m)/|\mathbf{d}_m|$ and $E_{mp} = \pm 1$ for
    the two beads of the chord (0 elsewhere).

    **Returns:** `(t, q, e)`: tangents `(N, 3)`, `q` `(3, 3, N)` (components leading),
    `e` `(N, N)` (a constant of `N`).
    """
    n = positions.shape[0]
    d = _tangent_chords(positions)
    length = safe_norm(d)
    inv = jnp.where(length > 0.0, 1.0 / jnp.where(length > 0.0, length, 1.0), 0.0)
    t = d * inv[:, None]
    tt = t.T[:, None] * t.T[None, :]
    q = (jnp.eye(3, dtype=positions.dtype)[:, :, None] - tt) * inv[None, None]
    e = np.zeros((n, n))
    rows = np.arange(1, n - 1)
    e[rows, rows + 1], e[rows, rows - 1] = 1.0, -1.0
    e[0, 1], e[0, 0], e[n - 1, n - 1], e[n - 1, n - 2] = 1.0, -1.0, 1.0, -1.0
    return t, q, jnp.asarray(e, dtype=positions.dtype)


@jax.jit
def curvature_vectors(positions: Positions) -> Vectors:
    r"""Discrete curvature vectors $\varkappa_n\hat{\mathbf{n}}_n$, shape `(N, 3)` (1 / length).

    At an interior bead the magnitude is the curvature of the circle through
    $\mathbf{R}_{n-1}, \mathbf{R}_n, \mathbf{R}_{n+1}$,
    $\varkappa_n = 2|\mathbf{b}_{n-1}\times\mathbf{b}_n| / (|\mathbf{b}_{n-1}||\mathbf{b}_n|
    |\mathbf{R}_{n+1}-\mathbf{R}_{n-1}|)$ (exact for beads on a circle), and the direction
    $\hat{\mathbf{n}}_n$ is that of $\hat{\mathbf{b}}_n - \hat{\mathbf{b}}_{n-1}$, towards the
    centre of curvature. Zero at the two end beads and where the filament is straight.
    """
    b = bonds(positions)
    bh = safe_normalize(b)
    b_prev, b_next = b[:-1], b[1:]
    chord = safe_norm(positions[2:] - positions[:-2])
    cross = safe_norm(jnp.cross(b_prev, b_next))
    denom = safe_norm(b_prev) * safe_norm(b_next) * chord
    kappa = 2.0 * cross / jnp.where(denom > 0.0, denom, 1.0)
    direction = safe_normalize(bh[1:] - bh[:-1])
    interior = kappa[:, None] * direction
    zero = jnp.zeros((1, 3), positions.dtype)
    return jnp.concatenate([zero, interior, zero])


def _any_perpendicular(t):
    """A unit vector perpendicular to unit `t`, smooth away from the switch point."""
    ex = jnp.array([1.0, 0.0, 0.0], t.dtype)
    ey = jnp.array([0.0, 1.0, 0.0], t.dtype)
    ref = jnp.where(jnp.abs(t[0]) < 0.9, ex, ey)
    return safe_normalize(ref - jnp.dot(ref, t) * t)


@jax.jit
def frenet_frame(positions: Positions) -> tuple[Vectors, Vectors, Vectors]:
    r"""Discrete Frenet-Serret frame $(\mathbf{t}_n, \mathbf{n}_n, \mathbf{b}_n)$ at each bead.

    $\mathbf{t}$ from `tangents`; $\mathbf{n}$ the part of the curvature vector normal to
    $\mathbf{t}$, normalised (at the ends the neighbouring bead's normal is used); where the
    filament is locally straight the normal is undefined and a fixed perpendicular to
    $\mathbf{t}$ is returned instead; $\mathbf{b} = \mathbf{t}\times\mathbf{n}$.

    **Returns:** three arrays of shape `(N, 3)`, orthonormal at every bead.
    """
    t = tangents(positions)
    k = curvature_vectors(positions)
    k = k.at[0].set(k[1]).at[-1].set(k[-2])
    k_perp = k - jnp.sum(k * t, axis=-1, keepdims=True) * t
    has_normal = jnp.sum(k_perp * k_perp, axis=-1, keepdims=True) > 1e-24
    n = jnp.where(has_normal, safe_normalize(k_perp), jax.vmap(_any_perpendicular)(t))
    return t, n, jnp.cross(t, n)


def _smooth_curvature_vectors(positions):
    r"""`curvature_vectors` in a form without a kink where the chain is straight:
    $2\cos(\phi/2)(\hat{\mathbf{b}}_n - \hat{\mathbf{b}}_{n-1})/|\mathbf{R}_{n+1} -
    \mathbf{R}_{n-1}|$ with $2\cos(\phi/2) = |\hat{\mathbf{b}}_{n-1} + \hat{\mathbf{b}}_n|$
    (the same vector: $2\sin\phi/(2\sin(\phi/2)) = 2\cos(\phi/2)$), a smooth function of the
    positions for non-degenerate bonds and $\phi < \pi$. The end beads take their neighbour's.
    Shape `(N, 3)` (1 / length)."""
    bh = safe_normalize(bonds(positions))
    chord = safe_norm(positions[2:] - positions[:-2])
    scale = safe_norm(bh[1:] + bh[:-1]) / jnp.where(chord > 0.0, chord, 1.0)
    k = scale[:, None] * (bh[1:] - bh[:-1])
    return jnp.concatenate([k[:1], k, k[-1:]])


@jax.jit
def active_axes(positions: Positions, direction_cosines, curvature_scale) -> Vectors:
    r"""Unit active axes $\mathbf{p}_n$ fixed in the local Frenet frame, regularised where the
    filament is straight; shape `(N, 3)`.

    The paper's general model (section III) sets $\mathbf{p}_n = \alpha\mathbf{t}_n +
    \beta\mathbf{n}_n + \gamma\mathbf{b}_n$ with direction cosines
    $\alpha^2 + \beta^2 + \gamma^2 = 1$. The Frenet normal $\mathbf{n}$ is undefined where the
    chain is locally straight, so the axis is built from the curvature vector itself: with
    $\mathbf{k}_n$ the part of the discrete curvature vector (`curvature_vectors`; at an end
    bead its neighbour's) normal to $\mathbf{t}_n$, $k = |\mathbf{k}_n|$ and $\varepsilon$ the
    `curvature_scale`,

    $$\mathbf{p}_n = \frac{\operatorname{sgn}(\alpha)\sqrt{\alpha^2k^2 + \varepsilon^2}\,
      \mathbf{t}_n + \beta\,\mathbf{k}_n + \gamma\,\mathbf{t}_n\times\mathbf{k}_n}
      {\sqrt{k^2 + \varepsilon^2}}$$

    ($\operatorname{sgn} 0 = +1$). It is a unit vector at every bead and a smooth function of
    the positions. Where $k \gg \varepsilon$ it is the Frenet axis
    $\alpha\mathbf{t} + \beta\mathbf{n} + \gamma\mathbf{b}$ (to $O(\varepsilon^2/k^2)$); as
    $k \to 0$ it turns continuously onto $\operatorname{sgn}(\alpha)\mathbf{t}$, tilting off it
    in proportion to the curvature, $\mathbf{p} \approx \operatorname{sgn}(\alpha)\mathbf{t} +
    (\beta\mathbf{k} + \gamma\mathbf{t}\times\mathbf{k})/\varepsilon$. On a straight filament
    every axis is $\pm\mathbf{t}$, so the straight stationary states are those of the
    tangent-only model, and $1/\varepsilon$ (a length) sets how strongly bending tilts the
    axes about them: the linear stability of the straight filament depends on $\varepsilon$
    when $\beta$ or $\gamma$ is nonzero.

    **Arguments:**

    - `positions`: `(N, 3)` (length).
    - `direction_cosines`: $(\alpha, \beta, \gamma)$, `(3,)` or per bead `(N, 3)`, each row of
      unit length (the caller normalises).
    - `curvature_scale`: $\varepsilon$ (1 / length), > 0.

    **Returns:** unit axes `(N, 3)`.
    """
    t = tangents(positions)
    k = _smooth_curvature_vectors(positions)
    k = k - jnp.sum(k * t, axis=-1, keepdims=True) * t
    k2 = jnp.sum(k * k, axis=-1, keepdims=True)
    c = jnp.broadcast_to(jnp.asarray(direction_cosines, positions.dtype), positions.shape)
    alpha, beta, gamma = c[:, 0:1], c[:, 1:2], c[:, 2:3]
    eps2 = jnp.asarray(curvature_scale, positions.dtype) ** 2
    along = jnp.where(alpha >= 0.0, 1.0, -1.0) * jnp.sqrt(alpha * alpha * k2 + eps2)
    return (along * t + beta * k + gamma * jnp.cross(t, k)) / jnp.sqrt(k2 + eps2)


def _banded_jacobian(fn, positions, half_width):
    r"""`fn(positions)` and its Jacobian `(N, 3, N, 3)`, for a chain-local map `fn`
    `(N, 3) -> (N, 3)` whose row $n$ depends on beads $n - w..n + w$ only, by $3(2w + 1)$
    forward passes of its linearisation: beads $2w + 1$ apart share a tangent (a colouring of
    the band), and each output row reads its entry from the tangent of the bead's colour.
    Exact, at $O(N)$ cost per pass."""
    n = positions.shape[0]
    colours = np.arange(n) % (2 * half_width + 1)
    n_col = min(n, 2 * half_width + 1)
    seeds = np.zeros((n_col, 3, n, 3))
    for c in range(n_col):
        for j in range(3):
            seeds[c, j, colours == c, j] = 1.0
    seeds = jnp.asarray(seeds.reshape(3 * n_col, n, 3), positions.dtype)
    value, linear = jax.linearize(fn, positions)
    out = jax.vmap(linear)(seeds)
    out = out.reshape(n_col, 3, n, 3)  # [colour, j, m, a]
    rows = np.arange(n)
    d = out[colours[None, :], :, rows[:, None], :]  # (m, p, j, a)
    band = np.abs(rows[:, None] - rows[None, :]) <= half_width
    d = jnp.where(band[:, :, None, None], d, 0.0)
    return value, jnp.transpose(d, (0, 3, 1, 2))  # (m, a, p, j)


# ----------------------------------------------------------------------------------------------
# Initial shapes (NumPy-backed constructors: they run once, outside any trace).


def _check_shape_args(n_beads, bond_length):
    if int(n_beads) != n_beads or n_beads < 3:
        raise ValueError(f"`n_beads` must be an integer >= 3; got {n_beads!r}.")
    check_positive("bond_length", bond_length)


def straight(
    n_beads: int,
    bond_length: float = 4.0,
    *,
    perturbation: float = 0.0,
    seed: int = 0,
) -> Positions:
    r"""A straight filament along $+x$ from the origin, with an optional random transverse kick.

    **Arguments:**

    - `n_beads`: number of beads, >= 3.
    - `bond_length`: bead spacing (length), > 0.
    - `perturbation`: standard deviation (length) of independent Gaussian displacements of every
      bead in $y$ and $z$, >= 0. The first bead is left at the origin.
    - `seed`: seed of the NumPy generator that draws the perturbation (reproducible).

    **Returns:** positions `(n_beads, 3)`, float64.
    """
    _check_shape_args(n_beads, bond_length)
    check_positive("perturbation", perturbation, allow_zero=True)
    n = int(n_beads)
    r = np.zeros((n, 3))
    r[:, 0] = bond_length * np.arange(n)
    if perturbation > 0:
        rng = np.random.default_rng(seed)
        r[1:, 1:] += perturbation * rng.standard_normal((n - 1, 2))
    return jnp.asarray(r)


def arc(n_beads: int, bond_length: float = 4.0, *, radius: float = 100.0) -> Positions:
    r"""Beads on a circular arc of radius `radius` in the $xy$ plane, chord `bond_length` apart.

    The first bead is at the origin with the first bond along $+x$, bending towards $+y$. Every
    bond has length exactly `bond_length` and every interior curvature is exactly `1 / radius`.

    **Arguments:** `n_beads` (>= 3); `bond_length` (> 0); `radius` (> `bond_length / 2`).

    **Returns:** positions `(n_beads, 3)`.
    """
    _check_shape_args(n_beads, bond_length)
    check_positive("radius", radius)
    if radius <= bond_length / 2:
        raise ValueError(
            f"`radius` must be > bond_length / 2 = {bond_length / 2!r}; got {radius!r}."
        )
    dtheta = 2.0 * np.arcsin(bond_length / (2.0 * radius))
    theta = dtheta * np.arange(int(n_beads))
    # On the circle of centre (0, R) through the origin; then rotate by -dtheta/2 so that the
    # first bond points along +x.
    r = np.stack([radius * np.sin(theta), radius * (1.0 - np.cos(theta)), 0.0 * theta], axis=1)
    c, s = np.cos(dtheta / 2.0), np.sin(dtheta / 2.0)
    rot = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    return jnp.asarray(r @ rot.T)


def helix(
    n_beads: int, bond_length: float = 4.0, *, radius: float = 10.0, pitch: float = 40.0
) -> Positions:
    r"""Beads on a right-handed helix about the $z$ axis, consecutive beads `bond_length` apart.

    $\mathbf{R}(\theta) = (\rho\cos\theta, \rho\sin\theta, p\theta/2\pi)$ with radius $\rho$ and
    pitch $p$; the angular step is solved so that every bond has length exactly `bond_length`.

    **Arguments:** `n_beads` (>= 3); `bond_length` (> 0); `radius` (> 0); `pitch` (>= 0).

    **Returns:** positions `(n_beads, 3)`.
    """
    _check_shape_args(n_beads, bond_length)
    check_positive("radius", radius)
    check_positive("pitch", pitch, allow_zero=True)
    if pitch == 0 and bond_length >= 2 * radius:
        raise ValueError("`radius` must exceed bond_length / 2 for a helix of zero `pitch`.")

    def chord(d):
        return np.hypot(2.0 * radius * np.sin(d / 2.0), pitch * d / (2.0 * np.pi))

    lo, hi = 0.0, np.pi
    if chord(hi) < bond_length:
        hi = 2.0 * np.pi * bond_length / max(pitch, 1e-300)
    for _ in range(200):  # bisection; chord is increasing on [0, pi] and beyond for pitch > 0
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if chord(mid) < bond_length else (lo, mid)
    theta = 0.5 * (lo + hi) * np.arange(int(n_beads))
    r = np.stack(
        [radius * np.cos(theta), radius * np.sin(theta), pitch * theta / (2.0 * np.pi)], axis=1
    )
    return jnp.asarray(r)


def check_filament_positions(positions, n_beads: int) -> None:
    """Trace-time shape check for filament positions."""
    check_positions("positions", positions, n=n_beads)
