"""A suspension of 64 extensile filaments of 32 beads (2048 beads, all coupled hydrodynamically).

Builds `jaxfil.Suspension` from the paper's filament (k = 1, b0 = 4a, kbar = 0.4, eta = 1/6,
s0 = 0.5), places 64 straight, randomly oriented, non-overlapping filaments on a 4 x 4 x 4
lattice (`jaxfil.lattice_suspension`), times one velocity evaluation (blocked pair sums over all
2048 beads: RPY, stresslets and WCA), integrates a short stretch with `simulate_suspension`
(explicit Tsit5), and saves the first and last frames under `experiments/output/`.

    python experiments/suspension_example.py [--t-final 40] [--spacing 80] [--seed 0]
"""

import argparse
import json
import pathlib
import time

import equinox as eqx
import jax
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import jaxfil  # noqa: E402

OUT = pathlib.Path(__file__).parent / "output"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-filaments", type=int, default=64)
    parser.add_argument("--n-beads", type=int, default=32)
    parser.add_argument("--t-final", type=float, default=40.0)
    parser.add_argument("--spacing", type=float, default=80.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()

    fil = jaxfil.ActiveFilament(n_beads=args.n_beads, stresslet=0.5)
    sus = jaxfil.Suspension(fil, args.n_filaments)
    r0 = jaxfil.lattice_suspension(
        args.n_filaments,
        args.n_beads,
        4.0,
        spacing=args.spacing,
        seed=args.seed,
        perturbation=0.05,
    )
    n_total = args.n_filaments * args.n_beads

    velocity = eqx.filter_jit(lambda m, r: m.velocity_unchecked(r))
    start = time.perf_counter()
    jax.block_until_ready(velocity(sus, r0))
    compile_s = time.perf_counter() - start
    times = []
    for _ in range(args.repeats):
        start = time.perf_counter()
        jax.block_until_ready(velocity(sus, r0))
        times.append(time.perf_counter() - start)
    per_eval = min(times)
    print(
        f"{args.n_filaments} filaments x {args.n_beads} beads = {n_total} beads: one velocity "
        f"evaluation {1e3 * per_eval:.1f} ms (best of {args.repeats}; first call with "
        f"compilation {compile_s:.1f} s)"
    )

    start = time.perf_counter()
    traj = jaxfil.simulate_suspension(sus, r0, args.t_final, n_saves=5)
    wall = time.perf_counter() - start
    steps = traj.stats["num_steps"]
    print(
        f"simulate_suspension to t = {args.t_final:g}: {steps} Tsit5 steps "
        f"({6 * steps} velocity evaluations plus rejected steps) in {wall:.1f} s"
    )
    displacement = np.linalg.norm(np.asarray(traj.positions[-1] - traj.positions[0]), axis=-1)
    print(f"bead displacement: mean {displacement.mean():.3g}, max {displacement.max():.3g}")

    OUT.mkdir(exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(11, 5.5), dpi=120)
    for ax, k in zip(axes, (0, -1), strict=True):
        jaxfil.plot_suspension(traj.positions[k], ax=ax, title=f"t = {float(traj.t[k]):.3g}")
    fig.suptitle(f"{args.n_filaments} extensile filaments of {args.n_beads} beads, s0 = 0.5")
    fig.tight_layout()
    png = OUT / f"suspension_{args.n_filaments}x{args.n_beads}.png"
    fig.savefig(png)
    plt.close(fig)
    summary = {
        "n_filaments": args.n_filaments,
        "n_beads": args.n_beads,
        "velocity_ms": 1e3 * per_eval,
        "compile_s": compile_s,
        "t_final": args.t_final,
        "num_steps": steps,
        "solve_s": wall,
    }
    png.with_suffix(".json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"wrote {png} and {png.with_suffix('.json')}")


if __name__ == "__main__":
    main()
