"""The `jaxfil` command line."""

import argparse
import pathlib
import sys
import time

DEFAULT_RUN = {
    "n_beads": 32,
    "stresslet": 0.5,
    "t_final": 3e5,
    "n_saves": 61,
    "perturbation": 0.05,
    "seed": 0,
}


def _version() -> str:
    from . import __version__

    return __version__


def _positive_float(name):
    def parse(text):
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number; got {text!r}") from None
        if not value > 0:
            raise argparse.ArgumentTypeError(f"{name} must be > 0; got {text!r}")
        return value

    return parse


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="jaxfil",
        description=(
            "Differentiable Brownian microhydrodynamics of active filaments "
            "(Laskar & Adhikari 2015) in JAX."
        ),
    )
    parser.add_argument("--version", action="version", version=f"jaxfil {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    run = sub.add_parser(
        "run",
        help="simulate an active filament and write a trajectory (HDF5) and a picture (PNG)",
        description=(
            "Simulate a free extensile filament at the paper's parameters (k = 1, b0 = 4a, "
            "kbar = 0.4, eta = 1/6) from a slightly perturbed straight shape, with full "
            "hydrodynamic interactions. Writes OUTPUT (HDF5: /t (T,), /positions (T, N, 3), the "
            "parameters and the jaxfil version as attributes) and OUTPUT with suffix .png."
        ),
    )
    run.add_argument("--output", "-o", default="jaxfil-output/run.h5", help="HDF5 path to write")
    run.add_argument("--n-beads", type=int, default=DEFAULT_RUN["n_beads"], help="beads (>= 3)")
    run.add_argument(
        "--stresslet", type=float, default=DEFAULT_RUN["stresslet"], help="s0 (> 0 extensile)"
    )
    run.add_argument(
        "--t-final",
        type=_positive_float("--t-final"),
        default=DEFAULT_RUN["t_final"],
        help="final time",
    )
    run.add_argument("--n-saves", type=int, default=DEFAULT_RUN["n_saves"], help="saved frames")
    run.add_argument("--quiet", "-q", action="store_true", help="print nothing but errors")
    return parser


def _write_outputs(path, trajectory, params):
    import h5py
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    t = np.asarray(trajectory.t)
    pos = np.asarray(trajectory.positions)
    with h5py.File(path, "w") as f:
        f.create_dataset("t", data=t)
        f.create_dataset("positions", data=pos)
        f.attrs["jaxfil_version"] = _version()
        f.attrs["config"] = "\n".join(f"{k} = {v!r}" for k, v in params.items())
    fig, ax = plt.subplots(figsize=(7, 4), dpi=120)
    colours = plt.cm.viridis(np.linspace(0, 1, len(t)))
    for k in range(0, len(t), max(1, len(t) // 12)):
        ax.plot(pos[k, :, 0], pos[k, :, 1], "o-", ms=2.5, lw=1, color=colours[k])
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x / a")
    ax.set_ylabel("y / a")
    sm = plt.cm.ScalarMappable(cmap="viridis", norm=plt.Normalize(t[0], t[-1]))
    fig.colorbar(sm, ax=ax, label="time")
    ax.set_title(f"free active filament, N = {pos.shape[1]}, $s_0$ = {params['stresslet']}")
    fig.tight_layout()
    png = path.with_suffix(".png")
    fig.savefig(png)
    plt.close(fig)
    return path, png


def _run(args) -> int:
    from . import ActiveFilament, SolveError, simulate, straight

    try:
        fil = ActiveFilament(n_beads=args.n_beads, stresslet=args.stresslet)
        r0 = straight(
            args.n_beads,
            float(fil.bond_length),
            perturbation=DEFAULT_RUN["perturbation"],
            seed=DEFAULT_RUN["seed"],
        )
        start = time.perf_counter()
        traj = simulate(fil, r0, args.t_final, n_saves=args.n_saves)
    except (ValueError, SolveError) as e:
        print(f"jaxfil run: error: {e}", file=sys.stderr)
        return 2
    elapsed = time.perf_counter() - start
    params = {
        "n_beads": args.n_beads,
        "stresslet": args.stresslet,
        "activity_number": float(fil.activity_number),
        "t_final": args.t_final,
        "n_saves": args.n_saves,
        **{k: v for k, v in DEFAULT_RUN.items() if k in ("perturbation", "seed")},
    }
    h5, png = _write_outputs(args.output, traj, params)
    if not args.quiet:
        print(
            f"jaxfil run: N = {args.n_beads}, A_s = {float(fil.activity_number):.4g}, "
            f"t = 0..{args.t_final:g}: {traj.stats['num_steps']} steps in {elapsed:.1f} s; "
            f"wrote {h5} and {png}"
        )
    return 0


def main(argv=None) -> int:
    """Entry point of the `jaxfil` console script."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    if args.command == "run":
        return _run(args)
    parser.error(f"unknown command {args.command!r}")  # pragma: no cover
    return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
