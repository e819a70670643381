"""A movie of the beating cilium in its flow, from `experiments/cilium_beat.py`'s runs.

    python experiments/cilium_beat.py          # first: the runs, saved as cilium_beat_tilt*.npz
    python experiments/movie_cilium.py [--tilt 45] [--frames 40] [--grid 90]

Takes the last beat period of the saved run (its period from cilium_beat.json), and draws each
frame's flow in the cilium's plane y = 0 (`ActiveFilament.flow` with the wall's kernels:
streamlines of (v_x, v_z) over log10|v|, the same colour range in every frame), the wall, the
beads at their true radius, and the instantaneous pumped flux Q(t) in the title. The last
frame, which closes the period, is dropped so that the GIF loops. Writes
`experiments/output/cilium_beat_tilt<deg>.gif`.
"""

import argparse
import json
import math
import pathlib

import jax.tree_util as jtu
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.animation import FuncAnimation, PillowWriter

import jaxfil

OUT = pathlib.Path(__file__).resolve().parent / "output"


def _flow(filament, positions, points):
    return filament.flow(positions, points)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tilt", type=float, default=45.0)
    p.add_argument("--frames", type=int, default=40)
    p.add_argument("--grid", type=int, default=90)
    p.add_argument("--fps", type=int, default=10)
    args = p.parse_args()
    runs = json.loads((OUT / "cilium_beat.json").read_text())
    row = next(r for r in runs["runs"] if r["tilt_deg"] == args.tilt)
    data = np.load(OUT / f"cilium_beat_tilt{args.tilt:g}.npz")
    t, pos = data["t"], data["positions"]
    n = pos.shape[1]
    tilt = math.radians(args.tilt)
    fil = jaxfil.ActiveFilament.from_activity_number(
        row["activity_number"],
        n_beads=n,
        boundary="clamped",
        fluid="wall",
        clamp_direction=(math.sin(tilt), 0.0, math.cos(tilt)),
    )
    period = row["period"]
    # one period ending at the last saved frame, resampled by linear interpolation in time
    ts = np.linspace(t[-1] - period, t[-1], args.frames + 1)[:-1]
    frames = np.stack(
        [np.stack([np.interp(ts, t, pos[:, b, c]) for c in range(3)], -1) for b in range(n)], 1
    )
    lo, hi = pos[t >= ts[0]].min(axis=(0, 1)), pos[t >= ts[0]].max(axis=(0, 1))
    extent = 1.15 * max(hi[0] - lo[0], hi[2]) + 8.0
    centre = np.array([0.5 * (lo[0] + hi[0]), 0.0, 0.5 * extent])  # from z = 0 up
    a = float(fil.bead_radius)
    fields, flux = [], []
    for r in frames:
        fields.append(
            jaxfil.flow_on_plane(
                jtu.Partial(_flow, fil, r), centre, "xz", extent, args.grid, beads=r, exclude=a
            )
        )
        flux.append(float(fil.volume_flux(r)))
    speed = np.stack([f[4] for f in fields])
    log_speed = np.log10(np.where(speed > 0.0, speed, np.nan))
    vmin, vmax = float(np.nanpercentile(log_speed, 2.0)), float(np.nanmax(log_speed))
    fig, ax = plt.subplots(figsize=(6.4, 5.6), dpi=90)
    mappable = plt.cm.ScalarMappable(plt.Normalize(vmin, vmax), cmap="viridis")
    fig.colorbar(mappable, ax=ax, label=r"$\log_{10}|\mathbf{v}|$", shrink=0.85)

    def draw(k):
        ax.clear()
        jaxfil.plot_flow(
            ax,
            *fields[k],
            beads=frames[k],
            bead_radius=a,
            plane="xz",
            vmin=vmin,
            vmax=vmax,
            colorbar=False,
            density=1.0,
        )
        ax.axhline(0.0, color="k", lw=4)
        ax.plot(frames[k, 0, 0], frames[k, 0, 2], "r^", ms=7, zorder=4)
        ax.set_xlabel("x / a")
        ax.set_ylabel("z / a")
        ax.set_title(
            f"cilium tilted {args.tilt:g} deg, A_s = {row['activity_number']:g}, N = {n}: "
            f"Q = {flux[k]:+.2f} (mean {row['mean_flux']:.2f})\n"
            f"t = {ts[k]:.4g}, frame {k + 1}/{len(ts)} of one period",
            fontsize=9,
        )
        return ()

    draw(0)
    fig.tight_layout()
    anim = FuncAnimation(fig, draw, frames=len(ts), blit=False)
    path = OUT / f"cilium_beat_tilt{args.tilt:g}.gif"
    anim.save(path, writer=PillowWriter(fps=args.fps))
    print(
        f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB); flux over the frames "
        f"{min(flux):.3g} to {max(flux):.3g}, mean of the frames {np.mean(flux):.4g}"
    )


if __name__ == "__main__":
    main()
