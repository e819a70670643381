r"""A movie of a beating tethered filament with its flow field (paper Fig. 3h and Movie II).

A tethered filament (hinged at bead 1, paper parameters a = 1, b0 = 4, k = 1, kbar = 0.4,
eta = 1/6, WCA on) is started straight with a small random transverse perturbation at each
activity number of `--activities` in turn (ascending; runs of `--t-final`), and the long-time
state of each run is classified (`jaxfil.classify_run`, last half of the frames). The first run
called "oscillating" is taken; if none is, the most dynamic state found is taken instead
(oscillating, then aperiodic, then translating and rotating, rotating, translating,
stationary; ties by the deformation ratio), and the output says so and names it.

The chosen run is then continued from its last frame for `--cycles` periods (a quarter of
`--t-final` without a period) with `--frames` uniformly spaced frames; the last of them, which
closes the cycle, is dropped, so that the GIF loops. The frames are turned rigidly (about the
pivot) so that the best-fit plane of the motion is the xy plane; the model is invariant under
rotations, so the flow of the turned frames is the turned flow. Each frame shows the fluid
velocity of the filament (paper Eq. 22, `ActiveFilament.flow`: potential and constraint forces
plus active stresslets) in that plane: streamlines of the in-plane components over
log10|v| (`jaxfil.flow_on_plane` and `jaxfil.plot_flow`), with the beads at their true radius
and the pivot marked. The grid, its extent and the colour range are the same for all frames.

Writes `experiments/output/beating_tethered_flow.gif` (matplotlib `PillowWriter`) and
`experiments/output/beating_tethered_flow.json` (the scan, the choice, its state and period).

    python experiments/movie_beating.py            # N = 32, scan A_s = 100, 200(, 400): ~4-5 min
    python experiments/movie_beating.py --quick    # N = 16, tiny grid, 8 frames: ~2 min
    python experiments/movie_beating.py --n-beads 48 --activities 60 120 240 --t-final 3e6
"""

import argparse
import json
import pathlib
import time

import jax.tree_util as jtu
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from fig4_local_relations import json_safe  # the same strict-JSON cleaning
from matplotlib.animation import FuncAnimation, PillowWriter

import jaxfil

OUT = pathlib.Path(__file__).resolve().parent / "output"
RANK = (
    "oscillating",
    "aperiodic",
    "translating and rotating",
    "rotating",
    "translating",
    "stationary",
)
FULL = {
    "n_beads": 32,
    "activities": [100.0, 200.0, 400.0],
    "t_final": 3e6,
    "n_saves": 601,
    "frames": 50,
    "grid": 110,
}
QUICK = {
    "n_beads": 16,
    "activities": [400.0, 1600.0],
    "t_final": 6e5,
    "n_saves": 161,
    "frames": 8,
    "grid": 24,
}


def _flow(filament, positions, points):
    return filament.flow(positions, points)


def scan(n, activities, t_final, n_saves):
    """Run each activity number in turn; stop at the first oscillating state."""
    r0 = jaxfil.straight(n, 4.0, perturbation=0.05, seed=1)
    runs = []
    for a_s in sorted(activities):
        fil = jaxfil.ActiveFilament.from_activity_number(a_s, n_beads=n, boundary="tethered")
        start = time.perf_counter()
        try:
            traj = jaxfil.simulate(fil, r0, t_final, n_saves=n_saves, max_steps=400_000)
        except jaxfil.SolveError as err:
            print(f"  A_s = {a_s:g}: solve failed ({err}); skipped", flush=True)
            continue
        c = jaxfil.classify_run(fil, traj.t, traj.positions)
        wall = time.perf_counter() - start
        print(f"  N = {n}, A_s = {a_s:7g}: {c.summary()} ({wall:.0f} s)", flush=True)
        runs.append(
            {
                "activity_number": a_s,
                "filament": fil,
                "t": np.asarray(traj.t),
                "positions": np.asarray(traj.positions),
                "classification": c,
                "wall_s": wall,
            }
        )
        if c.state == "oscillating":
            break
    return runs


def most_dynamic(runs):
    def key(run):
        c = run["classification"]
        return (RANK.index(c.state), -c.deformation)

    return min(runs, key=key)


def turn_to_xy(frames):
    """Frames `(T, N, 3)` turned about bead 1 of the first frame so that their best-fit plane is
    xy (a proper rotation: rows e1, e2, e1 x e2)."""
    _, normal, e1, e2 = jaxfil.best_fit_plane(frames)
    rotation = np.stack([e1, e2, normal])
    return (frames - frames[0, 0]) @ rotation.T


def render(fil, t, frames, grid, path, title, fps):
    a = float(fil.bead_radius)
    lo, hi = frames.min(axis=(0, 1)), frames.max(axis=(0, 1))
    centre = np.array([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), 0.0])
    extent = 1.25 * float(np.max(hi[:2] - lo[:2])) + 4.0 * a
    fields = []
    for pos in frames:
        flow_fn = jtu.Partial(_flow, fil, pos)
        fields.append(
            jaxfil.flow_on_plane(flow_fn, centre, "xy", extent, grid, beads=pos, exclude=a)
        )
    speed = np.stack([f[4] for f in fields])
    log_speed = np.log10(np.where(speed > 0.0, speed, np.nan))
    vmin = float(np.nanpercentile(log_speed, 2.0))
    vmax = float(np.nanmax(log_speed))

    fig, ax = plt.subplots(figsize=(6.4, 5.4), dpi=90)
    mappable = plt.cm.ScalarMappable(plt.Normalize(vmin, vmax), cmap="viridis")
    fig.colorbar(mappable, ax=ax, label=r"$\log_{10}|\mathbf{v}|$", shrink=0.85)

    def draw(k):
        ax.clear()
        jaxfil.plot_flow(
            ax,
            *fields[k],
            beads=frames[k],
            bead_radius=a,
            plane="xy",
            vmin=vmin,
            vmax=vmax,
            colorbar=False,
            density=1.0,
        )
        ax.plot(*frames[k, 0, :2], "r^", ms=7, zorder=4)
        ax.set_xlabel("in-plane $e_1$ / a")
        ax.set_ylabel("in-plane $e_2$ / a")
        ax.set_title(f"{title}\nt = {t[k]:.4g}  (frame {k + 1}/{len(t)})", fontsize=9)
        return ()

    draw(0)
    fig.tight_layout()  # once, with the labels and the title in place
    anim = FuncAnimation(fig, draw, frames=len(t), blit=False)
    anim.save(path, writer=PillowWriter(fps=fps))
    plt.close(fig)
    return {"extent": extent, "centre": centre.tolist(), "log10_speed_range": [vmin, vmax]}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--quick", action="store_true", help="N = 16, tiny grid, few frames")
    p.add_argument("--n-beads", type=int, help=f"beads (default {FULL['n_beads']})")
    p.add_argument("--activities", type=float, nargs="+", help="A_s to scan, ascending")
    p.add_argument("--t-final", type=float, help="duration of each scan run")
    p.add_argument("--n-saves", type=int, help="saved frames of each scan run")
    p.add_argument("--frames", type=int, help="frames of the movie")
    p.add_argument("--cycles", type=float, default=1.0, help="periods shown (oscillating)")
    p.add_argument("--grid", type=int, help="grid points per side of the flow")
    p.add_argument("--fps", type=int, default=10, help="frames per second of the GIF")
    p.add_argument("--out", type=pathlib.Path, default=OUT, help="output folder")
    args = p.parse_args(argv)
    opts = dict(QUICK if args.quick else FULL)
    for key in opts:
        if getattr(args, key) is not None:
            opts[key] = getattr(args, key)
    if opts["frames"] < 2 or opts["grid"] < 2 or args.cycles <= 0:
        p.error("--frames and --grid must be >= 2, --cycles > 0")
    args.out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    n = opts["n_beads"]

    print(f"scanning tethered N = {n}, A_s = {sorted(opts['activities'])}, t = {opts['t_final']:g}")
    runs = scan(n, opts["activities"], opts["t_final"], opts["n_saves"])
    if not runs:
        raise SystemExit("every scan run failed; nothing to film")
    chosen = runs[-1] if runs[-1]["classification"].state == "oscillating" else None
    if chosen is None:
        chosen = most_dynamic(runs)
        c = chosen["classification"]
        note = (
            f"no oscillating (beating) state found in the scan; the movie shows the most dynamic "
            f"state found, {c.state!r} at A_s = {chosen['activity_number']:g}"
        )
    else:
        note = "beating (oscillating) state found"
    c = chosen["classification"]
    fil = chosen["filament"]
    print(note)
    print(
        f"chosen: tethered N = {n}, A_s = {chosen['activity_number']:g} "
        f"(s0 = {float(np.mean(fil.stresslet)):.4g}), state {c.state!r}, period {c.period:.4g}"
    )

    duration = args.cycles * c.period if c.state == "oscillating" else 0.25 * opts["t_final"]
    t_end = float(chosen["t"][-1])
    more = jaxfil.simulate(
        fil,
        chosen["positions"][-1],
        duration,
        n_saves=opts["frames"] + 1,
        t0=t_end,
        max_steps=400_000,
    )
    t = np.asarray(more.t)[:-1]
    frames = turn_to_xy(np.asarray(more.positions)[:-1])
    out_of_plane = float(np.abs(frames[..., 2]).max())
    label = f"tethered N = {n}, A_s = {chosen['activity_number']:g}: {c.state}"
    if c.state == "oscillating":
        label += f", period {c.period:.3g}"
    path = args.out / "beating_tethered_flow.gif"
    picture = render(fil, t, frames, opts["grid"], path, label, args.fps)

    record = {
        "note": note,
        "n_beads": n,
        "boundary": "tethered",
        "scan": [
            {
                "activity_number": r["activity_number"],
                "t_final": opts["t_final"],
                "wall_s": r["wall_s"],
                **r["classification"].as_dict(),
            }
            for r in runs
        ],
        "chosen": {
            "activity_number": chosen["activity_number"],
            "stresslet": float(np.mean(fil.stresslet)),
            "state": c.state,
            "period": c.period,
            "beat_amplitude_rad": c.beat_amplitude,
            "movie_t": [float(t[0]), float(t[-1])],
            "frames": int(t.size),
            "grid": opts["grid"],
            "max_out_of_plane_distance": out_of_plane,
            **picture,
        },
    }
    json_path = args.out / "beating_tethered_flow.json"
    json_path.write_text(json.dumps(json_safe(record), indent=1) + "\n")
    print(
        f"wrote {path} ({t.size} frames, t = {t[0]:.4g} to {t[-1]:.4g}, grid {opts['grid']}^2, "
        f"largest distance from the plane {out_of_plane:.2g}) and {json_path.name} "
        f"({time.perf_counter() - start:.0f} s)"
    )


if __name__ == "__main__":
    main()
