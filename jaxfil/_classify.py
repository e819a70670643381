r"""Classification of the long-time state of a filament run (paper Fig. 3).

The last `window` fraction of the saved frames is analysed, with bead velocities from the model.
The criteria, in order:

1. **stationary**: over the window no bead moves by more than `rest_tol` times the contour
   length: $\max_t v_{\rm rms}(t)\,\Delta t_{\rm window} < $ `rest_tol` $L$.
2. Each frame's velocities are split into the best rigid motion (a translation
   $\mathbf{V}_{CM}$ for a free filament, none about a pivot, and a rotation $\boldsymbol\Omega$
   about the centre of mass or the pivot; see `angular_velocity`) and the rest, the
   deformation. The shape is **steady** when the rms deformation speed is below
   `rigid_tol` times the rms rigid speed (time averages over the window). A steady shape is then
   - **translating** when the rotational speed $|\boldsymbol\Omega| R_g$ is below `motion_tol`
     times $|\mathbf{V}_{CM}| + |\boldsymbol\Omega| R_g$ ($R_g$ the radius of gyration about
     the reference point),
   - **rotating** when $|\mathbf{V}_{CM}|$ is below `motion_tol` times that sum (a free
     filament whose centre of mass circles within `motion_tol` $R_g$ counts as rotating),
   - **translating and rotating** otherwise (the centre of mass moves on a helix or circle).
3. A changing shape is **oscillating** (a limit cycle) when the shape signal recurs: the
   normalised recurrence distance $d(\tau) = \langle|x(t+\tau)-x(t)|^2\rangle_t / (2\,
   \mathrm{var}\,x)$, after first rising above `2 period_tol`, has a local minimum below
   `period_tol` at some lag $\tau$ up to half the window; the first such lag is the period.
   Otherwise the state is **aperiodic**. The shape signal $x$ is the signed curvature
   profile in the best-fit plane when the motion is planar (`planarity` below $10^{-3} L$),
   else the curvature magnitudes (then the period of a beat symmetric under reflection may
   come out halved).

The thresholds are dimensionless and documented in `classify`; the result records the numbers
they were applied to, so that a borderline call can be checked.
"""

import dataclasses

import numpy as np

from ._model import ActiveFilament
from ._observables import (
    _rigid_fit,
    bead_velocities,
    best_fit_plane,
    planarity,
    signed_curvature,
    tangent_angles,
)

__all__ = ["Classification", "classify", "classify_run", "STATES"]

#: The labels `classify` returns.
STATES = (
    "stationary",
    "translating",
    "rotating",
    "translating and rotating",
    "oscillating",
    "aperiodic",
)


@dataclasses.dataclass(frozen=True)
class Classification:
    """The long-time state of a run and the measurements behind the call.

    **Fields:** `state` (one of `STATES`); `period` (time; `nan` unless oscillating);
    `speed` mean $|\\mathbf{V}_{CM}|$ (length / time; zero when pinned); `angular_speed` mean
    $|\\boldsymbol\\Omega|$ (1 / time); `deformation` rms deformation speed over rms rigid speed;
    `recurrence` the normalised recurrence distance at the period, or (aperiodic) the smallest
    one after the signal first decorrelated (see the module docs);
    `beat_amplitude` half the peak-to-peak tip tangent angle in the best-fit plane (rad);
    `planarity` largest distance from the best-fit plane over the window, over the contour
    length; `window` `(t_start, t_end)` analysed.
    """

    state: str
    period: float
    speed: float
    angular_speed: float
    deformation: float
    recurrence: float
    beat_amplitude: float
    planarity: float
    window: tuple

    def summary(self) -> str:
        """One line, e.g. `oscillating (period 1.2e+04), |V_CM| = 0, |Omega| = 3.1e-05`."""
        extra = f" (period {self.period:.4g})" if self.state == "oscillating" else ""
        return (
            f"{self.state}{extra}: |V_CM| = {self.speed:.3g}, |Omega| = {self.angular_speed:.3g}"
            f", deformation/rigid = {self.deformation:.2g}, planarity = {self.planarity:.2g}"
        )

    def as_dict(self) -> dict:
        """Plain floats and strings (for HDF5 attributes and JSON)."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(self).items()}


def _recurrence(x):
    """(first lag of a recurrence minimum, its distance, the smallest distance) of `x` `(T, D)`."""
    x = x - x.mean(axis=0)
    var = float(np.mean(np.sum(x * x, axis=1)))
    n = x.shape[0]
    lags = np.arange(1, n // 2 + 1)
    d = np.array([np.mean(np.sum((x[k:] - x[:-k]) ** 2, axis=1)) for k in lags]) / (2 * var)
    return lags, d


def classify(
    t,
    positions,
    velocities,
    *,
    boundary: str = "free",
    window: float = 0.5,
    rest_tol: float = 1e-3,
    rigid_tol: float = 0.02,
    motion_tol: float = 0.05,
    period_tol: float = 0.05,
) -> Classification:
    """Classify the long-time state from saved frames (see the module docs for the criteria).

    **Arguments:**

    - `t`: `(T,)` uniformly spaced save times.
    - `positions`, `velocities`: `(T, N, 3)` (length, length / time).
    - `boundary`: `"free"`, `"tethered"` or `"clamped"` (the reference point of rotation).
    - `window`: the fraction of the frames analysed, from the end, in (0, 1].
    - `rest_tol`, `rigid_tol`, `motion_tol`, `period_tol`: the thresholds, each in (0, 1).

    **Returns:** a `Classification`.
    """
    t = np.asarray(t, dtype=np.float64)
    r = np.asarray(positions, dtype=np.float64)
    v = np.asarray(velocities, dtype=np.float64)
    if r.ndim != 3 or r.shape[-1] != 3 or r.shape != v.shape or r.shape[0] != t.shape[0]:
        raise ValueError(
            "`positions` and `velocities` must both have shape (T, N, 3) with T = len(t); got "
            f"{r.shape}, {v.shape}, T = {t.shape[0]}."
        )
    if boundary not in ("free", "tethered", "clamped"):
        raise ValueError(f'`boundary` must be "free", "tethered" or "clamped"; got {boundary!r}.')
    if not 0 < window <= 1:
        raise ValueError(f"`window` must be in (0, 1]; got {window}.")
    for name, value in (
        ("rest_tol", rest_tol),
        ("rigid_tol", rigid_tol),
        ("motion_tol", motion_tol),
        ("period_tol", period_tol),
    ):
        if not 0 < value < 1:
            raise ValueError(f"`{name}` must be in (0, 1); got {value}.")
    start = int(np.floor((1 - window) * (t.size - 1)))
    t, r, v = t[start:], r[start:], v[start:]
    if t.size < 8:
        raise ValueError(f"the window holds {t.size} frames; at least 8 are needed.")
    length = float(np.mean(np.sum(np.linalg.norm(np.diff(r, axis=1), axis=-1), axis=-1)))
    span = float(t[-1] - t[0])
    flat = float(planarity(r).max()) / length
    _, normal, e1, e2 = best_fit_plane(r)
    tip_angle = tangent_angles(r, (e1, e2))[:, -1]
    amplitude = 0.5 * float(tip_angle.max() - tip_angle.min())

    def result(state, period=float("nan"), speed=0.0, ang=0.0, deform=0.0, rec=float("nan")):
        return Classification(
            state, period, speed, ang, deform, rec, amplitude, flat, (float(t[0]), float(t[-1]))
        )

    v_rms = np.sqrt(np.mean(np.sum(v * v, axis=-1), axis=-1))
    if v_rms.max() * span < rest_tol * length:
        return result("stationary")

    ref = r.mean(axis=1, keepdims=True) if boundary == "free" else r[:, :1]
    rel = r - ref
    v_ref = v.mean(axis=1, keepdims=True) if boundary == "free" else np.zeros_like(ref)
    omega = np.asarray(_rigid_fit(rel, v - v_ref))  # (T, 3)
    rigid = v_ref + np.cross(omega[:, None, :], rel)
    deform_speed = np.sqrt(np.mean(np.sum((v - rigid) ** 2, axis=-1), axis=-1))
    rigid_speed = np.sqrt(np.mean(np.sum(rigid**2, axis=-1), axis=-1))
    speed = float(np.mean(np.linalg.norm(v_ref[:, 0], axis=-1)))
    ang = float(np.mean(np.linalg.norm(omega, axis=-1)))
    r_g = float(np.mean(np.sqrt(np.mean(np.sum(rel**2, axis=-1), axis=-1))))
    deform = float(np.mean(deform_speed) / max(np.mean(rigid_speed), 1e-300))
    if deform < rigid_tol:
        total = speed + ang * r_g
        if ang * r_g < motion_tol * total:
            return result("translating", speed=speed, ang=ang, deform=deform)
        if speed < motion_tol * total:
            return result("rotating", speed=speed, ang=ang, deform=deform)
        return result("translating and rotating", speed=speed, ang=ang, deform=deform)

    shape = signed_curvature(r, normal) if flat < 1e-3 else np.abs(signed_curvature(r, normal))
    lags, d = _recurrence(shape)
    # recurrences count only after the signal has decorrelated from itself once
    risen = np.nonzero(d >= 2 * period_tol)[0]
    first = int(risen[0]) if risen.size else d.size
    interior = (d[1:-1] <= d[:-2]) & (d[1:-1] <= d[2:]) & (d[1:-1] < period_tol)
    found = np.nonzero(interior)[0] + 1
    found = found[found > first]
    if found.size:
        k = int(found[0])
        a, b, c = d[k - 1 : k + 2]
        denom = a - 2 * b + c
        shift = 0.5 * (a - c) / denom if denom > 0 else 0.0
        period = float((lags[k] + shift) * (t[1] - t[0]))
        return result("oscillating", period, speed, ang, deform, float(d[k]))
    rec = float(d[first:].min()) if first < d.size else float("nan")
    return result("aperiodic", speed=speed, ang=ang, deform=deform, rec=rec)


def classify_run(filament: ActiveFilament, t, positions, **kwargs) -> Classification:
    """`classify` with the bead velocities computed from `filament` at every saved frame."""
    v = bead_velocities(filament, positions)
    return classify(t, positions, v, boundary=filament.boundary, **kwargs)
