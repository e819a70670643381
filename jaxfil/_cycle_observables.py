r"""Observables of a periodic orbit (a beat), as differentiable functions of the orbit.

`jaxfil.limit_cycle` returns the orbit on a uniform phase grid, `LimitCycle.orbit` `(K, N, 3)`
at $t_k = kT/K$. A time average over the cycle is then the mean over the grid,

$$\langle f\rangle = \frac1T\int_0^T f(\mathbf{R}(t))\,dt \approx \frac1K\sum_{k=0}^{K-1}
  f(\mathbf{R}(t_k)),$$

the trapezoidal rule on a periodic function, which converges faster than any power of $1/K$
for a smooth orbit (an error of about the size of the $K$-th Fourier coefficient of $f$).
Every quantity here is such a mean, or a discrete Fourier coefficient on the same grid, of
functions of the orbit that JAX differentiates; the orbit's own derivative with respect to the
filament's parameters comes from the implicit function theorem in `limit_cycle`. So
`jax.grad` of any of them (or of a loss built from them) with respect to a stresslet or
rigidity profile costs one solve over the period with forward tangents, in either mode.

The body frame of a beat: origin at the pivot (tethered, clamped) or at the orbit's mean
centroid (free); $\mathbf{e}_3$ the normal of the best-fit plane of all the orbit's beads about
the origin (the axis of least spread); $\mathbf{e}_1$ the cycle mean of the end-to-end vector
$\mathbf{R}_N - \mathbf{R}_1$ (from the pivot to the tip, for a tethered or clamped chain),
projected onto that plane and normalised: the mean filament axis, a smooth function of the
orbit also for a beat that sweeps wider than it is long (where the principal axis in the plane
turns by 90 degrees); undefined for a state whose mean end-to-end vector vanishes (a tethered
filament turning whole turns); $\mathbf{e}_2 = \mathbf{e}_3\times\mathbf{e}_1$,
with the sign of $\mathbf{e}_3$ chosen so that the tip at phase 0 lies on the $+\mathbf{e}_2$
side of its mean position. For a relative periodic orbit (`limit_cycle(..., relative=True)`)
the shape-dependent quantities (body frame, waveform, amplitude) are those of the orbit seen
from the frame that moves with the rigid motion per period $e^{\xi}$ uniformly in time,
$\tilde{\mathbf{R}}(t) = e^{-(t/T)\xi}\mathbf{R}(t)$, which is periodic; the means of
power and force, frame-independent, are taken in the laboratory. The waveform is the tangent
angle $\psi_j(t)$ of bond $j$ in the $(\mathbf{e}_1, \mathbf{e}_2)$ plane (a planar beat's
full description; for a three-dimensional beat, that of its projection), continuous along the
chain.
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from ._limit_cycle import LimitCycle, _act, _exp_rigid
from ._model import ActiveFilament
from ._observables import _power, angular_velocity

__all__ = ["CycleObservables", "cycle_observables"]


class CycleObservables(eqx.Module):
    """Time averages and the waveform of a periodic orbit. See `cycle_observables`.

    **Fields** (all differentiable with respect to the filament's parameters):

    - `period`: $T$ (time); `frequency`: $\\omega = 2\\pi/T$ (1 / time).
    - `amplitude`: $\\sqrt2$ times the RMS distance of the last bead from its mean position
      over the cycle (length): $A$ for a tip moving as $A\\cos\\omega t$.
    - `power`: the mean dissipated power $\\langle P\\rangle$ (`jaxfil.dissipated_power`,
      energy / time); `elastic_power`: the mean of its `forces` part, $-\\langle dU/dt\\rangle$,
      which vanishes on a periodic orbit without tangential forces or swimming (a check).
    - `fluid_force`: `(3,)` the mean net force that the filament exerts on the fluid,
      $\\langle\\sum_n\\mathbf{F}_n + \\mathbf{F}^c\\rangle$, bead forces and the tether's or
      clamp's constraint force (force): the force it pumps with; zero for a free filament.
    - `thrust`: $\\langle\\ldots\\rangle\\cdot\\mathbf{e}_1$, the pumping force along the body axis
      (force): positive when the filament pushes fluid from its base towards its tip, so that
      it would drive a body fixed at its base forwards, base first.
    - `velocity`: `(3,)` the centroid's displacement over the period divided by $T$
      (length / time): the swimming velocity of a relative orbit (the chord of its circle
      when it also turns); zero for a periodic orbit.
    - `angular_velocity`: `(3,)` the cycle mean of the angular velocity of the best rigid
      rotation (`jaxfil.angular_velocity`, about the centroid or the pivot) (1 / time): the
      rate at which a relative orbit turns, whole turns per period included (which
      `LimitCycle.rotation` cannot tell).
    - `body_frame`: `(3, 3)` rows $\\mathbf{e}_1, \\mathbf{e}_2, \\mathbf{e}_3$ (see the module
      docstring); `origin`: `(3,)`.
    - `tangent_angle`: `(K, N - 1)` $\\psi_j(t_k)$ in the body frame (rad), the kymograph.
    - `harmonics`: `(n_harmonics, N - 1)` complex: $\\psi_j(t) = \\bar\\psi_j +
      \\mathrm{Re}\\sum_h c_{hj}e^{ih\\omega t}$, $c_{hj}$ for $h = 1..$`n_harmonics` (rad);
      $|c_{1j}|$ is the angle amplitude of bond $j$, $\\arg c_{1j}$ its phase.
    - `mean_tangent_angle`: `(N - 1,)` $\\bar\\psi_j$, the mean shape (rad).
    - `wave_number`: $k$ of the first harmonic, the amplitude-weighted mean of
      $-\\partial_s\\arg c_1$ along the filament (1 / length): positive for bending waves that
      run from the base to the tip, negative the other way, about 0 for a standing wave.
    - `wave_speed`: $\\omega/k$ (length / time), signed as `wave_number`.
    """

    period: jax.Array
    frequency: jax.Array
    amplitude: jax.Array
    power: jax.Array
    elastic_power: jax.Array
    fluid_force: jax.Array
    thrust: jax.Array
    velocity: jax.Array
    angular_velocity: jax.Array
    body_frame: jax.Array
    origin: jax.Array
    tangent_angle: jax.Array
    harmonics: jax.Array
    mean_tangent_angle: jax.Array
    wave_number: jax.Array
    wave_speed: jax.Array


def _body_frame(filament, orbit):
    """`(origin (3,), frame (3, 3))` of the module docstring."""
    if filament.boundary == "free":
        origin = jnp.mean(orbit, axis=(0, 1))
    else:
        origin = jnp.mean(orbit[:, 0], axis=0)  # the pivot (fixed, up to the orbit's tolerance)
    rel = (orbit - origin[None, None, :]).reshape(-1, 3)
    _, vecs = jnp.linalg.eigh(rel.T @ rel)  # ascending eigenvalues
    e3 = vecs[:, 0]  # the normal of the beat plane: its eigenvalue is well apart from the others
    # e1 along the mean end-to-end vector, not the principal axis: a wide beat's two in-plane
    # eigenvalues cross, where the principal axis turns by 90 degrees (and its derivative
    # diverges as 1 / (lambda_1 - lambda_2) on the way there)
    axis = jnp.mean(orbit[:, -1] - orbit[:, 0], axis=0)
    axis = axis - (axis @ e3) * e3
    e1 = axis / jnp.linalg.norm(axis)
    tip = orbit[0, -1] - jnp.mean(orbit[:, -1], axis=0)
    e3 = jnp.where(jnp.cross(e3, e1) @ tip < 0, -e3, e3)  # (not jnp.sign: 0 at a turning point)
    e2 = jnp.cross(e3, e1)
    return origin, jnp.stack([e1, e2, e3])


def _tangent_angles(frame, r):
    """`(N - 1,)` bond angles in the (e1, e2) plane, continuous along the chain (rad)."""
    b = r[1:] - r[:-1]
    x, y = b @ frame[0], b @ frame[1]
    first = jnp.arctan2(y[0], x[0])
    turns = jnp.arctan2(x[:-1] * y[1:] - y[:-1] * x[1:], x[:-1] * x[1:] + y[:-1] * y[1:])
    return jnp.concatenate([first[None], first + jnp.cumsum(turns)])


def cycle_observables(
    filament: ActiveFilament, cycle: LimitCycle, n_harmonics: int = 3
) -> CycleObservables:
    r"""Time averages, pumping force and waveform of a beat, from its periodic orbit.

    Means over `cycle.orbit`'s uniform phase grid (see the module docstring): spectrally
    accurate for a smooth orbit, once the grid resolves its harmonics (see `limit_cycle`'s
    `n_phases`: a beat's mean thrust needs about 256 phases for 1e-5). Differentiable:
    `jax.grad` of a function of the result with respect to the filament's parameters goes
    through `limit_cycle`'s implicit-function derivative, e.g.

    ```python
    def thrust_per_power(fil):
        cycle = jaxfil.limit_cycle(fil, x0, period)
        obs = jaxfil.cycle_observables(fil, cycle)
        return obs.thrust / obs.power

    jax.grad(thrust_per_power)(fil).bending_rigidity   # (N,) for a rigidity profile
    ```

    (the filament passed here must be the one the cycle was found for).

    **Arguments:**

    - `filament`: the model of the orbit.
    - `cycle`: its `LimitCycle` (`jaxfil.limit_cycle`).
    - `n_harmonics`: harmonics of the tangent angle to return, in [1, K/2 - 1] for the
      orbit's `K` phases.

    **Returns:** a `CycleObservables`.
    """
    if not isinstance(filament, ActiveFilament):
        raise ValueError("`filament` must be an ActiveFilament (the model of `cycle`).")
    if not isinstance(cycle, LimitCycle):
        raise ValueError("`cycle` must be a `LimitCycle` (from `jaxfil.limit_cycle`).")
    orbit = cycle.orbit
    if orbit.shape[1:] != (filament.n_beads, 3):
        raise ValueError(
            f"`cycle` is an orbit of {orbit.shape[1]} beads; `filament` has {filament.n_beads}."
        )
    n_phases = orbit.shape[0]
    top = n_phases // 2 - 1
    if isinstance(n_harmonics, bool) or int(n_harmonics) != n_harmonics:
        raise ValueError(f"`n_harmonics` must be an integer; got {n_harmonics!r}.")
    if not 1 <= n_harmonics <= top:
        raise ValueError(
            f"`n_harmonics` must be in [1, {top}] (K/2 - 1 for the orbit's K = {n_phases} "
            f"phases); got {n_harmonics}."
        )
    return _observables(
        filament, orbit, cycle.period, cycle.rigid_motion, cycle.rigid_center, int(n_harmonics)
    )


@eqx.filter_jit
def _observables(filament, lab, period, xi, center, n_harmonics):
    n_phases = lab.shape[0]
    velocities = jax.vmap(filament.velocity_unchecked)(lab)
    power = _power(filament, lab, velocities)
    forces = jax.vmap(filament._forces_impl)(lab)
    constraint = jax.vmap(filament._constraint_force_impl)(lab)
    fluid_force = jnp.mean(jnp.sum(forces, axis=1) + constraint, axis=0)
    rotation, shift = _exp_rigid(xi)
    start = jnp.mean(lab[0], axis=0)
    velocity = (rotation @ (start - center) + center + shift - start) / period
    # the orbit seen from the frame moving with exp((t / T) xi): periodic (the identity for a
    # periodic orbit, xi = 0)
    phases = jnp.arange(n_phases, dtype=lab.dtype) / n_phases
    orbit = jax.vmap(lambda y, s: _act(xi, y, center, -s))(lab, phases)

    origin, frame = _body_frame(filament, orbit)
    tip = orbit[:, -1]
    amplitude = jnp.sqrt(
        2.0 * jnp.mean(jnp.sum((tip - jnp.mean(tip, axis=0, keepdims=True)) ** 2, axis=-1))
    )

    psi = jax.vmap(lambda r: _tangent_angles(frame, r))(orbit)  # (K, N - 1)
    k = jnp.arange(n_phases)
    h = jnp.arange(1, n_harmonics + 1)
    basis = jnp.exp(-2j * jnp.pi * h[:, None] * k[None, :] / n_phases)  # (H, K)
    harmonics = (2.0 / n_phases) * basis @ psi.astype(basis.dtype)

    c1 = harmonics[0]
    weight = jnp.abs(c1[1:]) * jnp.abs(c1[:-1])
    step = jnp.angle(c1[1:] * jnp.conj(c1[:-1]))  # phase change from bond to bond
    bond = jnp.mean(jnp.linalg.norm(orbit[:, 1:] - orbit[:, :-1], axis=-1))
    wave_number = -jnp.sum(weight * step) / (jnp.sum(weight) * bond)
    frequency = 2.0 * jnp.pi / period
    return CycleObservables(
        period=period,
        frequency=frequency,
        amplitude=amplitude,
        power=jnp.mean(power[:, 0]),
        elastic_power=jnp.mean(power[:, 1]),
        fluid_force=fluid_force,
        thrust=fluid_force @ frame[0],
        velocity=velocity,
        angular_velocity=jnp.mean(angular_velocity(filament, lab, velocities), axis=0),
        body_frame=frame,
        origin=origin,
        tangent_angle=psi,
        harmonics=harmonics,
        mean_tangent_angle=jnp.mean(psi, axis=0),
        wave_number=wave_number,
        wave_speed=frequency / wave_number,
    )
