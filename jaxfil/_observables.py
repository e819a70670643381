r"""Observables of filament trajectories (paper Sec. IV, Figs. 3-4).

Pure functions of arrays: positions `(T, N, 3)` (or `(N, 3)` for one frame) and, where the
model is needed (velocities, Eqs. 23-24), an `ActiveFilament`. Velocities come from the model
at the saved frames (`filament.velocity`), not from finite differences in time.

- rigid motion: `centre_of_mass`, `centre_of_mass_velocity`, `angular_velocity` (about the
  centre of mass, or the pivot when tethered/clamped), `tip_trajectory`;
- the local relations of the paper: `curvature_chi` (Eq. 23) and `curvature_omega` (Eq. 24);
- shape: `best_fit_plane`, `planarity`, `tangent_angles` and `signed_curvature` (kymographs),
  `bending_modes` (which elastic modes a shape excites);
- oscillations: `dominant_frequency`, `beat_amplitude`;
- energetics: `dissipated_power` (the rate of work the beads do on the fluid).
"""

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._cache import call_stored
from ._geometry import bonds, curvature_vectors
from ._model import ActiveFilament
from ._validation import is_concrete

__all__ = [
    "centre_of_mass",
    "centre_of_mass_velocity",
    "angular_velocity",
    "tip_trajectory",
    "curvature_chi",
    "curvature_omega",
    "best_fit_plane",
    "planarity",
    "tangent_angles",
    "signed_curvature",
    "bending_modes",
    "dominant_frequency",
    "beat_amplitude",
    "bead_velocities",
    "local_active_velocities",
    "local_angular_velocity",
    "DissipatedPower",
    "dissipated_power",
]


def _frames(positions):
    positions = jnp.asarray(positions, jnp.float64)
    if positions.ndim not in (2, 3) or positions.shape[-1] != 3:
        raise ValueError(f"`positions` must have shape (N, 3) or (T, N, 3); got {positions.shape}.")
    return positions


def centre_of_mass(positions) -> jax.Array:
    """Mean bead position, `(..., 3)` for positions `(..., N, 3)` (length)."""
    return jnp.mean(_frames(positions), axis=-2)


def tip_trajectory(positions) -> jax.Array:
    """Position of the last bead (the free end), `(..., 3)` (length)."""
    return _frames(positions)[..., -1, :]


@eqx.filter_jit
def _velocities(filament, positions):
    return jax.vmap(filament.velocity_unchecked)(positions)


def bead_velocities(filament: ActiveFilament, positions) -> jax.Array:
    """Bead velocities from the model at every frame, `(T, N, 3)` (length / time)."""
    positions = _frames(positions)
    single = positions.ndim == 2
    frames = positions[None] if single else positions
    if is_concrete((filament, frames)):  # its traced program kept for later processes
        v = call_stored("velocities", _velocities, filament, frames)
    else:
        v = _velocities(filament, frames)
    return v[0] if single else v


def centre_of_mass_velocity(filament: ActiveFilament, positions, velocities=None) -> jax.Array:
    r"""$\mathbf{V}_{CM} = \frac1N\sum_n\dot{\mathbf{R}}_n$, `(..., 3)` (length / time).

    **Arguments:** `filament`; `positions` `(T, N, 3)` or `(N, 3)`; `velocities` of the same
    shape (default: from the model, `bead_velocities`).
    """
    v = bead_velocities(filament, positions) if velocities is None else jnp.asarray(velocities)
    return jnp.mean(v, axis=-2)


def _reference_point(filament, positions):
    if filament.boundary == "free":
        return jnp.mean(positions, axis=-2, keepdims=True)
    return positions[..., 0:1, :]


def _rigid_fit(rel, vel):
    """The angular velocity of the least-squares rigid rotation: solve I w = L."""
    r2 = jnp.sum(rel**2, axis=(-2, -1))
    eye = jnp.eye(3).reshape((1,) * r2.ndim + (3, 3))
    inertia = r2[..., None, None] * eye - jnp.einsum("...ni,...nj->...ij", rel, rel)
    ang_mom = jnp.sum(jnp.cross(rel, vel), axis=-2)  # (..., 3)
    # minimum-norm solution: a straight filament has no defined spin about its own axis
    return jnp.einsum("...ij,...j->...i", jnp.linalg.pinv(inertia, rtol=1e-10), ang_mom)


def angular_velocity(filament: ActiveFilament, positions, velocities=None) -> jax.Array:
    r"""Angular velocity $\boldsymbol{\Omega}$ of the best rigid rotation of the filament,
    `(..., 3)` (1 / time): about the centre of mass for a free filament (with $\mathbf{V}_{CM}$
    removed), about the pivot (bead 1) when tethered or clamped.

    $\boldsymbol{\Omega} = \mathbf{I}^{-1}\sum_n \mathbf{r}_n\times\mathbf{u}_n$ with
    $\mathbf{r}_n$ the positions and $\mathbf{u}_n$ the velocities relative to the reference
    point and $\mathbf{I} = \sum_n (r_n^2\mathbf{1} - \mathbf{r}_n\mathbf{r}_n)$: exact for a
    rigidly rotating filament; the spin about the axis of a straight filament is set to zero.
    """
    positions = _frames(positions)
    v = bead_velocities(filament, positions) if velocities is None else jnp.asarray(velocities)
    ref = _reference_point(filament, positions)
    rel = positions - ref
    if filament.boundary == "free":
        v = v - jnp.mean(v, axis=-2, keepdims=True)
    return _rigid_fit(rel, v)


def _active_prefactor(filament):
    s0 = jnp.mean(jnp.broadcast_to(filament.stresslet, (filament.n_beads,)))
    return s0 / (jnp.pi * filament.viscosity * filament.bond_length)


def curvature_chi(filament: ActiveFilament, positions) -> jax.Array:
    r"""The curvature vector of paper Eq. (23),
    $\boldsymbol{\chi} = -\frac{s_0}{4\pi\eta b_0}\langle\varkappa\hat{\mathbf{n}}\rangle$,
    `(..., 3)` (length / time): the nearest-neighbour estimate of $\mathbf{V}_{CM}$.

    $\langle\cdot\rangle$ is the mean over the $N$ beads of the discrete curvature vectors
    (`curvature_vectors`, zero at the ends); $s_0$ is the mean stresslet.
    """
    positions = _frames(positions)
    kn = jnp.vectorize(curvature_vectors, signature="(n,d)->(n,d)")(positions)
    return -0.25 * _active_prefactor(filament) * jnp.mean(kn, axis=-2)


def curvature_omega(filament: ActiveFilament, positions) -> jax.Array:
    r"""The curvature moment of paper Eq. (24),
    $\boldsymbol{\omega} = -\frac{s_0}{8\pi\eta b_0}\langle\varkappa\hat{\mathbf{n}}\times
    (\mathbf{R} - \mathbf{R}_{CM})\rangle$, `(..., 3)`: the paper's local estimate of
    $\boldsymbol{\Omega}_{CM}$. When tethered or clamped, the cross product is taken about the
    pivot and the prefactor is halved, as in the paper.

    Implemented as printed. It has the units of a velocity times a length, not of a rate, and
    on simulated runs it comes out opposite to $\boldsymbol\Omega$ and hundreds of times
    larger (`experiments/fig4_local_relations.py`); `local_angular_velocity` is the
    dimensionally consistent local estimate.
    """
    positions = _frames(positions)
    kn = jnp.vectorize(curvature_vectors, signature="(n,d)->(n,d)")(positions)
    rel = positions - _reference_point(filament, positions)
    factor = -0.125 if filament.boundary == "free" else -0.0625
    return factor * _active_prefactor(filament) * jnp.mean(jnp.cross(kn, rel), axis=-2)


def local_active_velocities(filament: ActiveFilament, positions) -> jax.Array:
    r"""The nearest-neighbour active velocity of each bead,
    $\mathbf{v}^{\rm loc}_n = -\frac{s_0}{4\pi\eta b_0}\varkappa_n\hat{\mathbf{n}}_n$,
    `(..., N, 3)` (length / time): the field whose mean is $\boldsymbol\chi$ (Eq. 23)."""
    positions = _frames(positions)
    kn = jnp.vectorize(curvature_vectors, signature="(n,d)->(n,d)")(positions)
    return -0.25 * _active_prefactor(filament) * kn


def local_angular_velocity(filament: ActiveFilament, positions) -> jax.Array:
    r"""The rotation of the local active velocity field, `(..., 3)` (1 / time): the best rigid
    rotation (as in `angular_velocity`, about the centre of mass or the pivot) of
    `local_active_velocities`.

    A dimensionally consistent local estimate of $\boldsymbol\Omega$: paper Eq. (24) as
    printed, `curvature_omega`, has the units of a velocity times a length, not of a rate (it
    lacks the inverse moment of inertia), so it can only agree with $\boldsymbol\Omega$ up to a
    conformation-dependent factor.
    """
    positions = _frames(positions)
    v = local_active_velocities(filament, positions)
    rel = positions - _reference_point(filament, positions)
    if filament.boundary == "free":
        v = v - jnp.mean(v, axis=-2, keepdims=True)
    return _rigid_fit(rel, v)


def best_fit_plane(positions):
    """The plane through all the beads of all the frames that fits them best (least squares).

    **Returns:** `(origin (3,), normal (3,), e1 (3,), e2 (3,))`: the centroid, the unit
    normal, and two in-plane unit vectors (`e1` along the largest spread), right-handed.
    """
    pts = np.asarray(_frames(positions)).reshape(-1, 3)
    origin = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - origin, full_matrices=False)
    e1, e2, normal = vt[0], vt[1], np.cross(vt[0], vt[1])
    return origin, normal, e1, e2


def planarity(positions) -> np.ndarray:
    """Largest distance of a bead from the best-fit plane of the whole trajectory, per frame,
    `(T,)` (length): zero for motion confined to one plane."""
    positions = np.asarray(_frames(positions))
    origin, normal, _, _ = best_fit_plane(positions)
    return np.abs((positions - origin) @ normal).max(axis=-1)


def tangent_angles(positions, plane=None) -> np.ndarray:
    r"""Angles of the bond tangents in a plane, unwrapped along the chain, `(T, N - 1)` (rad):
    the tangent-angle kymograph $\theta(s, t)$.

    **Arguments:** `positions` `(T, N, 3)`; `plane` `(e1, e2)` in-plane unit vectors (default:
    those of `best_fit_plane`).
    """
    positions = np.asarray(_frames(positions))
    if plane is None:
        _, _, e1, e2 = best_fit_plane(positions)
    else:
        e1, e2 = (np.asarray(e, dtype=np.float64) for e in plane)
    b = np.asarray(jnp.vectorize(bonds, signature="(n,d)->(m,d)")(positions))
    return np.unwrap(np.arctan2(b @ e2, b @ e1), axis=-1)


def bending_modes(positions, n_modes: int = 6, plane=None) -> np.ndarray:
    r"""Amplitudes of the bending modes in a shape: the cosine transform of the in-plane
    tangent angle, `(T, n_modes)` (rad).

    With bonds $j = 0..N-2$ at arclength $s_j = (j + \tfrac12)b$ and tangent angles
    $\theta_j$ (`tangent_angles`), $a_k = \frac{2}{N-1}\sum_j(\theta_j - \bar\theta)
    \cos(k\pi s_j/L)$, $k = 1..$`n_modes`, so that $\theta_j = \bar\theta + \sum_k a_k
    \cos(k\pi s_j/L)$ exactly when `n_modes` $= N - 2$ (the discrete cosines are orthogonal).
    Mode $k$ bends the filament with $k - 1$ inflection points and curvature $\propto
    \sin(k\pi s/L)$, zero at both ends as at a free or hinged end: $k = 1$ is the C shape of the
    first elastic eigenmode, $k = 2$ the S shape of the second, and so on (the eigenmodes of the
    discrete bending energy $\bar\kappa\sum(1 - \cos\phi)$ in the tangent angles, to second
    order). The mean angle $\bar\theta$ (the orientation) is removed.

    **Arguments:** `positions` `(T, N, 3)` or `(N, 3)`; `n_modes` in [1, N - 2]; `plane`
    `(e1, e2)` as in `tangent_angles` (default: the best-fit plane of all frames).

    **Returns:** `(T, n_modes)`, or `(n_modes,)` for one frame.
    """
    positions = np.asarray(_frames(positions))
    single = positions.ndim == 2
    frames = positions[None] if single else positions
    m = frames.shape[1] - 1  # bonds
    if int(n_modes) != n_modes or not 1 <= n_modes <= m - 1:
        raise ValueError(f"`n_modes` must be an integer in [1, {m - 1}] (N - 2); got {n_modes!r}.")
    theta = tangent_angles(frames, plane)
    theta = theta - theta.mean(axis=-1, keepdims=True)
    k = np.arange(1, int(n_modes) + 1)
    basis = np.cos(np.pi * np.outer(k, np.arange(m) + 0.5) / m)  # (n_modes, m)
    amp = (2.0 / m) * theta @ basis.T
    return amp[0] if single else amp


def signed_curvature(positions, normal=None) -> np.ndarray:
    r"""Curvature signed by the sense of bending about a plane normal, `(T, N)` (1 / length):
    $\varkappa_n\,\mathrm{sign}(\hat{\mathbf{t}}\times\hat{\mathbf{n}}\cdot\hat{\mathbf{z}})$
    with $\hat{\mathbf{z}}$ the normal (default: that of `best_fit_plane`). The curvature
    kymograph.
    """
    positions = np.asarray(_frames(positions))
    if normal is None:
        _, normal, _, _ = best_fit_plane(positions)
    kn = np.asarray(jnp.vectorize(curvature_vectors, signature="(n,d)->(n,d)")(positions))
    b = np.asarray(jnp.vectorize(bonds, signature="(n,d)->(m,d)")(positions))
    t = np.concatenate([b[..., :1, :], b[..., :-1, :] + b[..., 1:, :], b[..., -1:, :]], axis=-2)
    sense = np.sign(np.einsum("...i,i->...", np.cross(t, kn), np.asarray(normal)))
    return np.linalg.norm(kn, axis=-1) * sense


def dominant_frequency(t, signal) -> float:
    """The frequency (cycles / time) of the largest peak of the periodogram of a uniformly
    sampled signal `(T,)` or `(T, K)` (components summed), mean removed; refined by a
    parabola through the peak. `nan` for fewer than 4 samples."""
    t = np.asarray(t, dtype=np.float64)
    x = np.asarray(signal, dtype=np.float64)
    if x.shape[0] != t.shape[0]:
        raise ValueError(f"`signal` must have {t.shape[0]} samples; got {x.shape[0]}.")
    if t.size < 4:
        return float("nan")
    dt = np.diff(t)
    if not np.allclose(dt, dt[0], rtol=1e-6):
        raise ValueError("`t` must be uniformly spaced.")
    x = x.reshape(t.size, -1)
    x = x - x.mean(axis=0)
    power = (np.abs(np.fft.rfft(x * np.hanning(t.size)[:, None], axis=0)) ** 2).sum(axis=1)
    freqs = np.fft.rfftfreq(t.size, dt[0])
    k = int(np.argmax(power[1:]) + 1)
    if 1 <= k < power.size - 1:
        a, b, c = np.log(power[k - 1 : k + 2] + 1e-300)
        shift = 0.5 * (a - c) / (a - 2 * b + c) if (a - 2 * b + c) != 0 else 0.0
        return float((k + shift) * (freqs[1] - freqs[0]))
    return float(freqs[k])


def beat_amplitude(signal) -> float:
    """Half the peak-to-peak excursion of a signal `(T,)` (its units)."""
    x = np.asarray(signal, dtype=np.float64)
    return 0.5 * float(x.max() - x.min())


class DissipatedPower(NamedTuple):
    """The rate of work the beads do on the fluid, split by source (energy / time), each of
    shape `(...)` (one value a frame). See `dissipated_power`."""

    total: jax.Array
    forces: jax.Array
    active: jax.Array


# One-body dissipation constants (exterior Stokes flows of a sphere of radius a):
# - the minimal model's stresslet flow -(7a^3/6) F^1 grad G : s is exactly the flow of a sphere
#   whose surface moves with (7/5) s . rho (its value on |x| = a), whose dissipation is
#   4 pi eta a^3 E:E for a surface velocity E . rho: 4 pi eta a^3 (7/5)^2 s:s;
# - a motile sphere's degenerate quadrupole (a^3 / 2r^3)(3 xx - I) . q is the flow of a squirmer
#   with B1 = 3|q|/2, which dissipates (16 pi / 3) eta a B1^2 = 12 pi eta a |q|^2.
# Both are checked against volume integrals of 2 eta E:E of the flow functions (tests).
STRESSLET_DISSIPATION = 4.0 * (7.0 / 5.0) ** 2
SQUIRMER_DISSIPATION = 12.0


@eqx.filter_jit
def _power(filament, positions, velocities):
    def one(r, v):
        f = filament._forces_impl(r)
        drive = v
        active = jnp.zeros((), r.dtype)
        eta, a = filament.viscosity, filament.bead_radius
        if filament.motile:
            q = filament.swimming_velocities(r)
            drive = v - q
            active = active + SQUIRMER_DISSIPATION * jnp.pi * eta * a * jnp.sum(q**2)
        if filament.hydrodynamics == "full":
            s = filament._stresslets_impl(r)
            active = active + STRESSLET_DISSIPATION * jnp.pi * eta * a**3 * jnp.sum(s**2)
        forces = jnp.sum(f * drive)
        return jnp.stack([forces + active, forces, active])

    return jax.vmap(one)(positions, velocities)


def dissipated_power(filament: ActiveFilament, positions, velocities=None) -> DissipatedPower:
    r"""The power the filament puts into the fluid, which the fluid dissipates, at every frame.

    In the model's superposition approximation each bead exerts on the fluid the one-body
    traction of its force, of its active slip and (when motile) of its swimming mode, and its
    surface moves with its velocity $\mathbf{V}_n$ plus that slip. The work rate
    $\sum_n\oint\mathbf{u}_n\cdot\mathbf{f}_n\,dS$ is then

    $$P = \underbrace{\sum_n \mathbf{F}_n\cdot(\mathbf{V}_n - \mathbf{q}_n)}_{\texttt{forces}}
    + \underbrace{\sum_n\Big[4\pi\eta a^3\big(\tfrac75\big)^2\,\mathbf{s}_n:\mathbf{s}_n
    + 12\pi\eta a\,|\mathbf{q}_n|^2\Big]}_{\texttt{active}},$$

    with $\mathbf{F}_n = -\nabla_n U + \alpha\mathbf{t}_n$ the bead forces (`filament.forces`;
    the tether's constraint force acts on the pinned bead and does no work),
    $\mathbf{V}_n$ the model's velocities, $\mathbf{s}_n$ the stresslets and $\mathbf{q}_n$
    the swimming velocities. The constants are those of exact single-sphere flows: the
    stresslet flow of the minimal model (CONVENTIONS: $-\frac{7a^3}{6}\mathcal{F}^1\nabla
    \mathbf{G}:\mathbf{s}$) is the exterior flow of a sphere whose surface moves with
    $\frac75\mathbf{s}\cdot\boldsymbol\rho$, and a motile bead's quadrupole flow is that of a
    squirmer with $B_1 = \frac32|\mathbf{q}|$; each matches the volume integral
    $2\eta\int\mathbf{E}:\mathbf{E}\,dV$ of the flow (tested). For $s_n = s_0(\mathbf{t}
    \mathbf{t} - \mathbf{I}/3)$ the active term is $\frac{392}{75}\pi\eta a^3\sum_n s_{0,n}^2$,
    independent of the shape.

    Without tangential forces or swimming, `forces` $= -dU/dt$ (the release rate of elastic and
    steric energy), so over a steady state (rotating, translating, or a limit cycle) its mean
    vanishes and the mean power is the active one; for a passive filament it is
    $\mathbf{F}\cdot\boldsymbol\mu\mathbf{F}\ge 0$. With `hydrodynamics="local"` the
    stresslets make no flow and contribute nothing; motile beads still swim and do. With
    `faxen=False` (point stresslets, as in Jayaraman et al.) the same one-body constant is used:
    a point singularity has no surface to dissipate on, so the Faxen-corrected sphere stands in.

    **Arguments:** `filament`; `positions` `(T, N, 3)` or `(N, 3)` (length); `velocities` of the
    same shape (default: from the model, `bead_velocities`).

    **Returns:** `DissipatedPower(total, forces, active)`, each `(T,)` (or scalars for one
    frame), energy / time.
    """
    positions = _frames(positions)
    v = bead_velocities(filament, positions) if velocities is None else jnp.asarray(velocities)
    if v.shape != positions.shape:
        raise ValueError(
            f"`velocities` must have the shape of `positions`, {positions.shape}; got {v.shape}."
        )
    single = positions.ndim == 2
    out = _power(filament, positions[None] if single else positions, v[None] if single else v)
    if single:
        out = out[0]
    return DissipatedPower(out[..., 0], out[..., 1], out[..., 2])
