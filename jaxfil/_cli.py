"""The `jaxfil` command line."""

import argparse
import sys
import time

RUN_DESCRIPTION = """\
Simulate an active filament and write its trajectory (HDF5), a picture (PNG) and a movie (GIF).

With no CONFIG, the built-in default runs: a free extensile filament at the paper's parameters
(N = 32, k = 1, b0 = 4a, kbar = 0.4, eta = 1/6, s0 = 0.5, A_s = 620), with full hydrodynamic
interactions, from a straight shape with a small random transverse perturbation, to t = 3e5: it
buckles and becomes motile.

CONFIG is a TOML file; every key is optional and defaults to the built-in run:

  [filament]  n_beads (>= 3), bead_radius (> 0), bond_length (> 0), spring_constant (> 0),
              bending_rigidity (kbar, > 0), boundary ("free" | "tethered" | "clamped"),
              self_avoidance_strength (WCA epsilon, >= 0), self_avoidance_range (sigma, > 0),
              clamp_direction ([x, y, z])
  [fluid]     viscosity (> 0), temperature (kT, >= 0; > 0 runs Brownian dynamics),
              hydrodynamics ("full" | "local"), faxen (true | false)
  [activity]  stresslet (s0: a number or n_beads numbers) or activity_number (A_s = L s0 / kappa,
              kappa = kbar / b0), self_propulsion (v_s), tangential_force (alpha)
  [initial]   shape ("straight" | "arc" | "helix"), perturbation (>= 0, random displacement
              scale), seed, radius and pitch (arc, helix); or positions_file (.npy, (N, 3))
  [run]       t_final (> 0), n_saves (>= 2 frames, both ends included), rtol, atol (> 0),
              solver ("kvaerno5" | "kvaerno3" | "tsit5" | "dopri8"; "euler" when Brownian),
              chunks (>= 1: the run is written to disk chunk by chunk), seed (noise), dt (Brownian)
  [output]    path (.h5, relative to the working directory), picture (true | false),
              movie (true | false)

Unknown keys and out-of-range values are errors naming the key. The HDF5 file holds /t (T,),
/positions (T, N, 3) and attributes config (the resolved configuration as TOML text),
jaxfil_version, status, num_steps, wall_time_s. An interrupted run keeps every completed chunk;
`jaxfil run --resume OUT.h5` continues it.
"""


def _version() -> str:
    from . import __version__

    return __version__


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
        help="simulate a filament: trajectory (HDF5), picture (PNG), movie (GIF)",
        description=RUN_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    run.add_argument("config", nargs="?", metavar="CONFIG.toml", help="run configuration")
    run.add_argument("--output", "-o", metavar="PATH", help="HDF5 file (overrides output.path)")
    run.add_argument("--quiet", "-q", action="store_true", help="no progress bar or messages")
    run.add_argument("--resume", metavar="PATH", help="continue the interrupted run stored in PATH")
    return parser


def _outputs(path, config, quiet):
    import h5py
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .plotting import animate, plot_conformations

    with h5py.File(path, "r") as f:
        t, positions = f["t"][...], f["positions"][...]
    fil = config["filament"]
    act = config["activity"]
    activity = (
        f"$A_s$ = {act['activity_number']:g}"
        if "activity_number" in act
        else f"$s_0$ = {act['stresslet']}"
    )
    title = f"{fil['boundary']} filament, N = {fil['n_beads']}, {activity}"
    written = []
    if config["output"]["picture"]:
        fig = plot_conformations(t, positions, title=title)
        png = path.with_suffix(".png")
        fig.savefig(png)
        plt.close(fig)
        written.append(png)
    if config["output"]["movie"]:
        gif = path.with_suffix(".gif")
        animate(t, positions, gif, title=title)
        written.append(gif)
    return written


def _run(args) -> int:
    from ._integrate import SolveError
    from ._io import load_config, resolve_config
    from ._run import resume, run

    def log(message):
        if not args.quiet:
            from tqdm import tqdm

            tqdm.write(f"jaxfil run: {message}", file=sys.stderr)
            sys.stderr.flush()

    start = time.perf_counter()
    try:
        if args.resume:
            if args.config or args.output:
                raise ValueError("--resume takes the configuration and path from the file.")
            path, config = resume(args.resume, progress=not args.quiet, log=log)
        else:
            config = load_config(args.config) if args.config else resolve_config()
            path, config = run(config, args.output, progress=not args.quiet, log=log)
        written = _outputs(path, config, args.quiet)
    except (ValueError, SolveError) as e:
        print(f"jaxfil run: error: {e}", file=sys.stderr)
        return 2
    if not args.quiet:
        names = ", ".join(str(p) for p in [path, *written])
        print(f"jaxfil run: done in {time.perf_counter() - start:.1f} s; wrote {names}")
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
