"""Pictures and movies of filament trajectories (matplotlib, no screen needed)."""

import numpy as np

__all__ = ["plot_conformations", "animate"]


def _plane_axes(positions):
    """The two Cartesian axes with the largest spread (a fixed, readable projection)."""
    from ._flowfield import PLANES, best_plane

    return PLANES[best_plane(positions.reshape(-1, 3))]


def plot_conformations(t, positions, *, ax=None, n_shown=12, title=None):
    """Draw conformations over time, coloured by time, projected on the plane of largest spread.

    **Arguments:** `t` `(T,)`; `positions` `(T, N, 3)`; `ax` a matplotlib axis (a new figure if
    `None`); `n_shown` how many conformations to draw; `title`.

    **Returns:** the matplotlib figure.
    """
    import matplotlib.pyplot as plt

    t = np.asarray(t)
    positions = np.asarray(positions)
    i, j = _plane_axes(positions)
    if ax is None:
        fig, ax = plt.subplots(figsize=(7, 4.5), dpi=120)
    else:
        fig = ax.figure
    norm = plt.Normalize(t[0], t[-1])
    frames = np.unique(np.linspace(0, len(t) - 1, min(n_shown, len(t))).astype(int))
    for k in frames:
        ax.plot(
            positions[k, :, i],
            positions[k, :, j],
            "o-",
            ms=2.5,
            lw=1,
            color=plt.cm.viridis(norm(t[k])),
        )
    ax.plot(positions[:, 0, i], positions[:, 0, j], ":", color="0.5", lw=0.8, label="bead 1")
    ax.set_aspect("equal", adjustable="datalim")
    names = "xyz"
    ax.set_xlabel(f"{names[i]} / a")
    ax.set_ylabel(f"{names[j]} / a")
    fig.colorbar(plt.cm.ScalarMappable(norm=norm, cmap="viridis"), ax=ax, label="time")
    if title:
        ax.set_title(title)
    ax.legend(loc="best", fontsize="small")
    fig.tight_layout()
    return fig


def animate(t, positions, path, *, fps=12, max_frames=120, title=None):
    """Write an animated GIF of a trajectory to `path` (Pillow, bundled with matplotlib).

    **Arguments:** `t` `(T,)`; `positions` `(T, N, 3)`; `path` output file; `fps`; `max_frames`
    (frames are subsampled evenly beyond it); `title`.
    """
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    t = np.asarray(t)
    positions = np.asarray(positions)
    i, j = _plane_axes(positions)
    frames = np.unique(np.linspace(0, len(t) - 1, min(max_frames, len(t))).astype(int))
    fig, ax = plt.subplots(figsize=(5, 4), dpi=80)
    xy = positions[..., [i, j]]
    lo, hi = xy.reshape(-1, 2).min(0), xy.reshape(-1, 2).max(0)
    pad = 0.05 * (hi - lo).max() + 2.0
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    (line,) = ax.plot([], [], "o-", ms=3, lw=1.2, color="tab:blue")
    label = ax.text(0.02, 0.95, "", transform=ax.transAxes, va="top")
    if title:
        ax.set_title(title)

    def draw(k):
        line.set_data(xy[k, :, 0], xy[k, :, 1])
        label.set_text(f"t = {t[k]:.4g}")
        return line, label

    anim = FuncAnimation(fig, draw, frames=frames, blit=True)
    anim.save(str(path), writer=PillowWriter(fps=fps))
    plt.close(fig)
