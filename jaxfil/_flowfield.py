r"""Flow fields on planes: grids, evaluation, and streamline pictures (paper Figs. 1-3).

The fluid velocity of a filament (paper Eq. 22, `ActiveFilament.flow`) or of single spheres
(`flow_from_forces`, `flow_from_stresslets`, `flow_from_quadrupoles`) is evaluated on a square
grid in a Cartesian plane and drawn as streamlines of the in-plane components over a background
coloured by $\log_{10}|\mathbf{v}|$, with the beads as filled circles of their true radius.

Matplotlib is imported inside the plotting functions only, and never told which backend to
use: that is the caller's choice (`matplotlib.use("Agg")` for files without a screen).
"""

import math

import equinox as eqx
import jax.tree_util as jtu
import numpy as np

from . import _hydro as hydro
from ._validation import check_positions, check_positive

__all__ = [
    "plane_grid",
    "best_plane",
    "flow_on_plane",
    "plot_flow",
    "plot_filament_flow",
    "plot_single_sphere_modes",
]

#: The Cartesian planes, by name, and the axes (horizontal, vertical) that span them.
PLANES = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}


# ----------------------------------------------------------------------------------------------
# Argument checks.


def _check_plane(plane, *, allow_auto=False):
    allowed = (*PLANES, "auto") if allow_auto else tuple(PLANES)
    if plane not in allowed:
        raise ValueError(f"`plane` must be one of {allowed}; got {plane!r}.")


def _check_extent(extent):
    if isinstance(extent, bool | str) or np.ndim(extent) != 0:
        raise ValueError(f"`extent` must be a positive number (length); got {extent!r}.")
    check_positive("extent", extent)


def _check_n(n):
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 2:
        raise ValueError(f"`n` must be an integer >= 2 (grid points per side); got {n!r}.")


def _check_center(center):
    center = np.asarray(center, dtype=np.float64)
    if center.shape != (3,) or not np.all(np.isfinite(center)):
        raise ValueError(f"`center` must be a finite point of shape (3,); got {center!r}.")
    return center


def _check_axes(axes):
    message = f"`axes` must be two distinct Cartesian axes in (0, 1, 2); got {axes!r}."
    try:
        axes = tuple(axes)
    except TypeError:
        raise ValueError(message) from None
    if len(axes) != 2 or axes[0] == axes[1] or any(i not in (0, 1, 2) for i in axes):
        raise ValueError(message)
    return int(axes[0]), int(axes[1])


# ----------------------------------------------------------------------------------------------
# Grids and evaluation.


def plane_grid(center, axes, extent, n):
    r"""A square grid of field points in the plane spanned by two Cartesian axes.

    The plane passes through `center`; the grid covers the square
    $[c_i - e/2, c_i + e/2]\times[c_j - e/2, c_j + e/2]$ with `n` evenly spaced points per
    side (the edges included), and the third coordinate of every point is that of `center`.

    **Arguments:**

    - `center`: `(3,)` centre of the square (length).
    - `axes`: `(i, j)`, two distinct Cartesian axes in `(0, 1, 2)`: `i` is the horizontal
      coordinate and `j` the vertical one (e.g. `(0, 1)` for the $xy$ plane).
    - `extent`: side length $e$ of the square (length), > 0.
    - `n`: points per side, an integer >= 2.

    **Returns:** `(points, X, Y)`: the field points `(n*n, 3)`, and their in-plane coordinates
    `X`, `Y` of shape `(n, n)` in `numpy.meshgrid` (`"xy"`) order, `X[k, l]` the `l`-th value of
    coordinate `i` and `Y[k, l]` the `k`-th value of coordinate `j`, so that
    `points[:, i] == X.ravel()` and `points[:, j] == Y.ravel()` (float64 NumPy arrays).
    """
    center = _check_center(center)
    i, j = _check_axes(axes)
    _check_extent(extent)
    _check_n(n)
    offsets = np.linspace(-0.5 * extent, 0.5 * extent, int(n))
    X, Y = np.meshgrid(center[i] + offsets, center[j] + offsets)
    points = np.tile(center, (X.size, 1))
    points[:, i] = X.ravel()
    points[:, j] = Y.ravel()
    return points, X, Y


def best_plane(positions) -> str:
    r"""The Cartesian plane that holds most of the spread of a conformation.

    The plane is the one whose normal axis has the smallest variance of the bead coordinates,
    so that the projection on it keeps the most of the conformation's variance. Ties (e.g. a
    straight filament, with equal zero spread along two axes) go to the plane whose normal has
    the larger index: `"xy"` before `"xz"` before `"yz"`.

    **Arguments:** `positions` `(N, 3)` bead positions (length).

    **Returns:** `"xy"`, `"xz"` or `"yz"`.
    """
    check_positions("positions", positions)
    variance = np.var(np.asarray(positions, dtype=np.float64), axis=0)
    # Spreads equal to round-off count as tied, so the choice is reproducible.
    tied = variance <= variance.min() + 1e-12 * max(variance.max(), 1e-300)
    normal = int(np.flatnonzero(tied)[-1])
    return {2: "xy", 1: "xz", 0: "yz"}[normal]


@eqx.filter_jit
def _evaluate(flow_fn, points):
    return flow_fn(points)


def flow_on_plane(flow_fn, center, plane, extent, n, *, beads=None, exclude=None):
    r"""Evaluate a flow on a square grid in a Cartesian plane.

    The flow function is compiled with `equinox.filter_jit`: its array leaves are traced, so a
    pytree callable such as `jax.tree_util.Partial(filament.flow, positions)` is compiled once
    and reused for other positions, parameters and filaments of the same structure; a new
    `lambda` is compiled at every call.

    **Arguments:**

    - `flow_fn`: `points (P, 3) -> velocities (P, 3)`, e.g. a `jax.tree_util.Partial` of
      `ActiveFilament.flow` or of `jaxfil.flow_from_stresslets`.
    - `center`: `(3,)` centre of the grid (length).
    - `plane`: `"xy"`, `"xz"` or `"yz"`; its first letter is the horizontal axis (see
      `best_plane` to choose one from a conformation).
    - `extent`: side of the square (length), > 0.
    - `n`: grid points per side, an integer >= 2.
    - `beads`: optional `(N, 3)` bead positions; grid points closer than `exclude` to any of
      them are masked. Give both `beads` and `exclude`, or neither.
    - `exclude`: masking distance (length), > 0, e.g. the bead radius: inside a bead the flow
      functions return rigid-body values, not fluid velocities.

    **Returns:** `(X, Y, U, V, speed)`, each `(n, n)` (float64 NumPy arrays): the grid
    coordinates (as in `plane_grid`), the in-plane velocity components along the horizontal
    and vertical axes, and the full speed $|\mathbf{v}|$ (all three components), with NaN at
    masked points. `plot_flow(ax, *flow_on_plane(...))` draws it.
    """
    _check_plane(plane)
    if (beads is None) != (exclude is None):
        raise ValueError("give both `beads` and `exclude` to mask points near beads, or neither.")
    points, X, Y = plane_grid(center, PLANES[plane], extent, n)
    v = np.array(_evaluate(flow_fn, points), dtype=np.float64)
    if v.shape != points.shape:
        raise ValueError(
            f"`flow_fn` must map points (P, 3) to velocities (P, 3); got shape {v.shape} "
            f"for {points.shape[0]} points."
        )
    if beads is not None:
        check_positions("beads", beads)
        check_positive("exclude", exclude)
        near = np.zeros(points.shape[0], dtype=bool)
        for bead in np.asarray(beads, dtype=np.float64):
            near |= np.sum((points - bead) ** 2, axis=1) < exclude**2
        v[near] = np.nan
    i, j = PLANES[plane]
    shape = X.shape
    speed = np.linalg.norm(v, axis=1)
    return X, Y, v[:, i].reshape(shape), v[:, j].reshape(shape), speed.reshape(shape)


# ----------------------------------------------------------------------------------------------
# Pictures.


def plot_flow(
    ax,
    X,
    Y,
    U,
    V,
    speed,
    *,
    beads=None,
    bead_radius=1.0,
    plane="xy",
    density=1.2,
    cmap="viridis",
    vmin=None,
    vmax=None,
    colorbar=True,
):
    r"""Draw a planar flow: streamlines over a background coloured by $\log_{10}|\mathbf{v}|$.

    Masked (NaN) points are left blank and stop the streamlines. The colour range defaults to
    the 2nd percentile and the maximum of $\log_{10}|\mathbf{v}|$, so that a few points near
    stagnation points (where the logarithm dives) do not wash out the picture.

    **Arguments:**

    - `ax`: the matplotlib axis to draw on.
    - `X`, `Y`, `U`, `V`, `speed`: `(n, n)` arrays as returned by `flow_on_plane` (evenly
      spaced grid in `numpy.meshgrid` order).
    - `beads`: optional `(N, 3)` bead positions, drawn as filled circles projected on `plane`.
    - `bead_radius`: radius of the circles (length), > 0; the true bead radius $a$.
    - `plane`: `"xy"`, `"xz"` or `"yz"`: projects `beads` and names the axes.
    - `density`: streamline density (`matplotlib.axes.Axes.streamplot`).
    - `cmap`, `vmin`, `vmax`: colour map and range of $\log_{10}|\mathbf{v}|$.
    - `colorbar`: add a colour bar next to `ax`.

    **Returns:** `(mesh, streamlines, circles, colorbar)`: the `QuadMesh` of the background,
    the `StreamplotSet`, the `PatchCollection` of the beads (`None` without `beads`) and the
    `Colorbar` (`None` when `colorbar=False`).
    """
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle

    _check_plane(plane)
    check_positive("bead_radius", bead_radius)
    X, Y, U, V, speed = (np.asarray(z, dtype=np.float64) for z in (X, Y, U, V, speed))
    if not X.shape == Y.shape == U.shape == V.shape == speed.shape or X.ndim != 2:
        raise ValueError(
            "`X`, `Y`, `U`, `V` and `speed` must be 2-d arrays of one shape (n, n); got shapes "
            f"{[z.shape for z in (X, Y, U, V, speed)]}."
        )
    log_speed = np.log10(speed, out=np.full_like(speed, np.nan), where=speed > 0.0)
    if vmin is None:
        vmin = np.nanpercentile(log_speed, 2.0)
    if vmax is None:
        vmax = np.nanmax(log_speed)
    mesh = ax.pcolormesh(
        X, Y, log_speed, cmap=cmap, vmin=vmin, vmax=vmax, shading="nearest", rasterized=True
    )
    streams = ax.streamplot(
        X[0], Y[:, 0], U, V, density=density, color="w", linewidth=0.7, arrowsize=1.1
    )
    circles = None
    if beads is not None:
        check_positions("beads", beads)
        i, j = PLANES[plane]
        centres = np.asarray(beads, dtype=np.float64)[:, [i, j]]
        circles = PatchCollection(
            [Circle(c, bead_radius) for c in centres],
            facecolor="0.2",
            edgecolor="w",
            linewidth=0.5,
            zorder=3,
        )
        ax.add_collection(circles)
    ax.set_xlim(X[0, 0], X[0, -1])
    ax.set_ylim(Y[0, 0], Y[-1, 0])
    ax.set_aspect("equal")
    ax.set_xlabel(f"{plane[0]} / a")
    ax.set_ylabel(f"{plane[1]} / a")
    bar = None
    if colorbar:
        bar = ax.figure.colorbar(mesh, ax=ax, label=r"$\log_{10}|\mathbf{v}|$", shrink=0.85)
    return mesh, streams, circles, bar


def _filament_flow(filament, positions, points):
    return filament.flow(positions, points)


def plot_filament_flow(
    filament, positions, *, plane="auto", extent=None, n=120, ax=None, title=None
):
    r"""Picture of the flow around a filament state (paper Figs. 2 and 3).

    Evaluates `filament.flow` (potential and constraint forces, active stresslets and, for
    motile beads, quadrupoles; paper Eq. 22) on a square grid through the centre of the
    conformation's bounding box, masks the beads' interiors, and draws streamlines over
    $\log_{10}|\mathbf{v}|$ with the beads at their true radius. The compiled flow is reused
    for any filament and conformation of the same number of beads and options.

    **Arguments:**

    - `filament`: an `ActiveFilament`.
    - `positions`: `(N, 3)` bead positions (length).
    - `plane`: `"auto"` (`best_plane` of the conformation), `"xy"`, `"xz"` or `"yz"`.
    - `extent`: side of the square (length), > 0; default 1.3 times the conformation's largest
      in-plane size, beads included.
    - `n`: grid points per side, an integer >= 2.
    - `ax`: a matplotlib axis to draw on; a new figure when `None`.
    - `title`: axis title.

    **Returns:** the matplotlib figure.
    """
    _check_plane(plane, allow_auto=True)
    check_positions("positions", positions, n=filament.n_beads)
    positions = np.asarray(positions, dtype=np.float64)
    if plane == "auto":
        plane = best_plane(positions)
    a = float(filament.bead_radius)
    lo, hi = positions.min(axis=0), positions.max(axis=0)
    if extent is None:
        extent = 1.3 * (float(np.max((hi - lo)[list(PLANES[plane])])) + 2.0 * a)
    flow_fn = jtu.Partial(_filament_flow, filament, positions)
    field = flow_on_plane(flow_fn, 0.5 * (lo + hi), plane, extent, n, beads=positions, exclude=a)
    if ax is None:
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6.0, 5.0), dpi=120)
    plot_flow(ax, *field, beads=positions, bead_radius=a, plane=plane)
    if title is not None:
        ax.set_title(title)
    return ax.figure


def plot_single_sphere_modes(a=1.0, eta=1.0 / 6.0, *, extent=None, n=120):
    r"""The three irreducible flows around a single active sphere (paper Fig. 1), in $xy$.

    (a) $\mathcal{F}^0\mathbf{G}\cdot\mathbf{F}$, a sphere pulled by a force $\mathbf{F} =
    6\pi\eta a\,\hat{\mathbf{x}}$ (Stokeslet with its Faxen correction; the sphere moves at unit
    speed); (b) $\mathcal{F}^1\nabla\mathbf{G}:\mathbf{s}$, the minimal flow of a non-motile
    active sphere, $\mathbf{s} = \hat{\mathbf{x}}\hat{\mathbf{x}} - \mathbf{I}/3$ (extensile,
    $s_0 = 1$); (c) $\nabla^2\mathbf{G}\cdot\mathbf{q}$, the degenerate quadrupole of a sphere
    swimming at $\mathbf{q} = \hat{\mathbf{x}}$. Each panel has its own colour bar of
    $\log_{10}|\mathbf{v}|$; the sphere's interior is masked and drawn.

    **Arguments:**

    - `a`: sphere radius (length), > 0.
    - `eta`: viscosity, > 0.
    - `extent`: side of each square (length), > 0; default $12a$.
    - `n`: grid points per side, an integer >= 2.

    **Returns:** the matplotlib figure (1 x 3 panels, each with a colour bar).
    """
    import matplotlib.pyplot as plt

    check_positive("a", a)
    check_positive("eta", eta)
    if extent is None:
        extent = 12.0 * a
    r = np.zeros((1, 3))
    ex = np.array([[1.0, 0.0, 0.0]])
    s = (np.outer(ex[0], ex[0]) - np.eye(3) / 3.0)[None]
    modes = (
        (
            r"(a) force, $\mathcal{F}^0\mathbf{G}\cdot\mathbf{F}$",
            jtu.Partial(hydro.flow_from_forces, r=r, F=6.0 * math.pi * eta * a * ex, a=a, eta=eta),
        ),
        (
            r"(b) stresslet, $\mathcal{F}^1\nabla\mathbf{G}:\mathbf{s}$",
            jtu.Partial(hydro.flow_from_stresslets, r=r, s=s, a=a),
        ),
        (
            r"(c) quadrupole, $\nabla^2\mathbf{G}\cdot\mathbf{q}$",
            jtu.Partial(hydro.flow_from_quadrupoles, r=r, q=ex, a=a),
        ),
    )
    fig, axes = plt.subplots(1, 3, figsize=(15.0, 4.4), dpi=120)
    for ax, (title, flow_fn) in zip(axes, modes, strict=True):
        field = flow_on_plane(flow_fn, r[0], "xy", extent, n, beads=r, exclude=a)
        plot_flow(ax, *field, beads=r, bead_radius=a, plane="xy")
        ax.set_title(title)
    fig.tight_layout()
    return fig
