"""The beating cilium and the flux it pumps along the wall.

    python experiments/cilium_beat.py [--n-beads 32] [--activity 100] [--tilt 0 45]
        [--t-final 2e7]

A clamped filament standing on the no-slip wall from height 3a (paper parameters; its straight
state loses stability at a Hopf bifurcation at A_c = 64.8, `experiments/cilium_threshold.py`),
its first bond tilted by `--tilt` degrees from the wall normal towards +x, started straight
with a small kick in the x-z plane and run by `jaxfil.simulate` well above threshold. For each
tilt: the state of the second half (`jaxfil.classify_run`: period, amplitude), the
instantaneous pumped flux Q(t) along x (`ActiveFilament.volume_flux`: the rate at which fluid
crosses any half-plane x = const standing on the wall) and its average over the whole periods
of the second half. An upright cilium beats symmetrically about the normal (mirror x -> -x
with a half-period shift), so its mean flux vanishes but for round-off and its sampling; a
tilted one beats asymmetrically and pumps.

Writes `experiments/output/cilium_beat.{json,png}` and prints a summary.
"""

import argparse
import json
import math
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxfil

OUT = pathlib.Path(__file__).resolve().parent / "output"


def start_shape(n, b0, height, tilt, kick, seed=0):
    """Straight along the tilted clamp direction from (0, 0, height), kicked in the x-z plane."""
    d = np.array([math.sin(tilt), 0.0, math.cos(tilt)])
    normal = np.array([math.cos(tilt), 0.0, -math.sin(tilt)])
    s = b0 * np.arange(n)
    rng = np.random.default_rng(seed)
    r = np.array([0.0, 0.0, height]) + s[:, None] * d
    r[2:] += kick * rng.normal(size=(n - 2, 1)) * normal
    return jnp.asarray(r), d


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n-beads", type=int, default=32)
    p.add_argument("--activity", type=float, default=100.0)
    p.add_argument("--tilt", type=float, nargs="+", default=[0.0, 45.0])
    p.add_argument("--t-final", type=float, default=2e7)
    p.add_argument("--n-saves", type=int, default=801)
    p.add_argument("--height", type=float, default=3.0)
    p.add_argument("--explicit", action="store_true", help="Tsit5 (quick checks of the script)")
    args = p.parse_args()
    results = {"args": vars(args), "runs": []}
    for tilt_deg in args.tilt:
        tilt = math.radians(tilt_deg)
        r0, d = start_shape(args.n_beads, 4.0, args.height, tilt, kick=0.05)
        fil = jaxfil.ActiveFilament.from_activity_number(
            args.activity,
            n_beads=args.n_beads,
            boundary="clamped",
            fluid="wall",
            clamp_direction=tuple(d),
        )
        start = time.perf_counter()
        traj = jaxfil.simulate(
            fil,
            r0,
            args.t_final,
            n_saves=args.n_saves,
            rtol=1e-7,
            atol=1e-9,
            max_steps=400_000,
            progress=False,
        )
        took = time.perf_counter() - start
        t, pos = np.asarray(traj.t), np.asarray(traj.positions)
        OUT.mkdir(exist_ok=True)
        np.savez_compressed(OUT / f"cilium_beat_tilt{tilt_deg:g}.npz", t=t, positions=pos)
        half = len(t) // 2
        c = jaxfil.classify_run(fil, t[half:], traj.positions[half:])
        flux = np.asarray(jax.jit(jax.vmap(fil.volume_flux))(traj.positions))
        row = {
            "tilt_deg": tilt_deg,
            "activity_number": args.activity,
            "seconds": took,
            "steps": int(traj.stats["num_steps"]),
            "state": c.state,
            "period": float(c.period),
            "beat_amplitude": float(c.beat_amplitude),
            "planarity": float(c.planarity),
            "min_height": float(pos[..., 2].min()),
        }
        if math.isfinite(c.period) and c.period > 0:
            n_per = int((t[-1] - t[half]) // c.period)
            sel = t >= t[-1] - n_per * c.period
            ts, qs = t[sel], flux[sel]
            mean = float(np.trapezoid(qs, ts) / (ts[-1] - ts[0]))
            row.update(
                periods_averaged=n_per,
                mean_flux=mean,
                flux_amplitude=float(0.5 * (qs.max() - qs.min())),
                mean_flux_per_period=mean * float(c.period),
            )
        results["runs"].append(row)
        results.setdefault("series", []).append(
            {
                "t": t.tolist(),
                "flux": flux.tolist(),
                "tip": pos[:, -1].tolist(),
                "shapes": pos[half :: max(1, (len(t) - half) // 40)].tolist(),
            }
        )
        print(json.dumps(row), flush=True)
    OUT.mkdir(exist_ok=True)
    (OUT / "cilium_beat.json").write_text(json.dumps(results))
    plot(results)


def plot(results):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = results["runs"]
    fig, axes = plt.subplots(2, len(runs), figsize=(4.6 * len(runs), 7.5), squeeze=False)
    for k, (row, series) in enumerate(zip(runs, results["series"], strict=True)):
        ax = axes[0, k]
        for shape in series["shapes"]:
            s = np.asarray(shape)
            ax.plot(s[:, 0], s[:, 2], "-", color="C0", alpha=0.35, lw=1)
        ax.axhline(0.0, color="k", lw=2)
        ax.set_aspect("equal")
        ax.set_xlabel("x / a")
        ax.set_ylabel("z / a")
        ax.set_title(
            f"tilt {row['tilt_deg']:.0f} deg, A_s = {row['activity_number']:.0f}: {row['state']}",
            fontsize=9,
        )
        ax = axes[1, k]
        t = np.asarray(series["t"])
        ax.plot(t, series["flux"], lw=0.8)
        if "mean_flux" in row:
            ax.axhline(
                row["mean_flux"],
                color="C3",
                label=f"mean over {row['periods_averaged']} periods: {row['mean_flux']:.3g}",
            )
            ax.legend(fontsize=8)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_xlabel("t")
        ax.set_ylabel("pumped flux Q (a^3 / time)")
    fig.tight_layout()
    fig.savefig(OUT / "cilium_beat.png", dpi=120)


if __name__ == "__main__":
    main()
