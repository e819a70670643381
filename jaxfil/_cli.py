"""The `jaxfil` command line."""

import argparse
import sys
import time

import jax

from ._cache import CompileTime

RUN_DESCRIPTION = """\
Simulate an active filament and write its trajectory (HDF5), a picture (PNG) and a movie (GIF).

With no CONFIG, the built-in default runs: a free extensile filament at the paper's parameters
(N = 32, k = 1, b0 = 4a, kbar = 0.4, eta = 1/6, s0 = 0.5, A_s = 620), with full hydrodynamic
interactions, from a straight shape with a small random transverse perturbation, to t = 3e5: it
buckles and becomes motile.

CONFIG is a TOML file; every key is optional and defaults to the built-in run:

  [filament]  n_beads (>= 3), bead_radius (> 0), bond_length (> 0), spring_constant (> 0),
              bending_rigidity (kbar, > 0: a number or n_beads numbers, one per joint),
              boundary ("free" | "tethered" | "clamped"),
              self_avoidance_strength (WCA epsilon, >= 0), self_avoidance_range (sigma, > 0,
              default 2 bead_radius),
              clamp_direction ([x, y, z]; default [1, 0, 0], [0, 0, 1] at a wall)
  [fluid]     viscosity (> 0), temperature (kT, >= 0; > 0 runs Brownian dynamics),
              hydrodynamics ("full" | "local"), faxen (true | false),
              fluid ("unbounded" | "wall": a no-slip wall at z = 0, fluid in z > 0; the
              shape starts at initial.height, tethered and clamped filaments standing along
              clamp_direction), wall_strength (WCA epsilon of the wall, >= 0),
              wall_range (its sigma, > 0, default bead_radius)
  [activity]  stresslet (s0: a number or n_beads numbers) or activity_number (A_s = L s0 / kappa,
              kappa = kbar / b0), self_propulsion (v_s), tangential_force (alpha),
              active_axis ([alpha, beta, gamma]: the active axis in the Frenet frame, default
              [1, 0, 0], the tangent), axis_curvature_scale (> 0, default 1e-3 / bead_radius:
              below this curvature the axis turns onto the tangent)
  [initial]   shape ("straight" | "arc" | "helix"), perturbation (>= 0, random displacement
              scale), seed, radius and pitch (arc, helix); or positions_file (.npy, (N, 3));
              height (> 0, default 3 bead_radius: the first bead's height at a wall)
  [run]       t_final (> 0), n_saves (>= 2 frames, both ends included), rtol, atol (> 0),
              solver ("rodas5p", linearly implicit, the default | "kvaerno5" | "kvaerno3" |
              "tsit5" | "dopri8"; "euler" when Brownian),
              chunks (1 to n_saves - 1, default min(10, n_saves - 1): the run is written to
              disk chunk by chunk), seed (noise), dt (Brownian, <= the save interval),
              noise ("cholesky", the default | "lanczos": the Brownian noise from a Lanczos
              square root of the mobility, faster from N ~ 64) and lanczos_iterations
              (1 to 3N, default 16),
              root_find_kappa (in (0, 1), default 0.01) and root_find_max_steps (>= 1, default
              10): the implicit solvers' chord-Newton stopping rule (diffrax VeryChord); 0.5 and
              30 took 2.2-2.5x fewer steps on beating and curling states
  [output]    path (.h5, relative to the working directory), picture (true | false),
              movie (true | false), length_unit and time_unit (optional H5MD unit strings,
              e.g. "um" and "s", written to the file; default: none, the configuration's own
              units)
  [suspension] (optional) n_filaments (>= 1) free copies of [filament] in one fluid, all
              beads coupled hydrodynamically, WCA between all non-bonded beads; straight
              filaments on a cubic lattice of the given spacing (default: contour length +
              WCA range), random orientations from seed, non-overlapping; block_size (rows
              per block of the pair sums; 0 = direct). The solver defaults to "tsit5", no
              movie, positions (T, M, N, 3); positions_file then holds (M, N, 3)

Defaults that depend on other keys follow them unless set: chunks = min(10, n_saves - 1),
self_avoidance_range = 2 bead_radius, the solver "euler" when temperature > 0 ("tsit5" for a
suspension), and the Brownian step dt = 0.02 (6 pi eta a / k), rounded down to a whole number of
steps per save interval (a dt you set must not exceed the save interval t_final / (n_saves - 1)).

Unknown keys and out-of-range values are errors naming the key. The HDF5 file is H5MD 1.1
(/particles/filament/position/{value,time,step}, read by MDAnalysis; `jaxfil export` writes
extended XYZ and VTK for OVITO and ParaView) and keeps jaxfil's names as links: /t (T,),
/positions (T, N, 3); attributes config (the resolved configuration as TOML text),
jaxfil_version, status, num_steps, wall_time_s, and when complete state (the classified
long-time state: stationary, translating, rotating, translating and rotating, oscillating,
aperiodic), state_summary and classification (JSON: the observables behind the call, criteria
in `help(jaxfil.classify)`, and the mean dissipated power). An interrupted run keeps every
completed chunk; `jaxfil run --resume OUT.h5` continues it.
"""


STABILITY_DESCRIPTION = """\
Find the activity at which the straight stationary filament loses stability (paper Sec. V).

Evaluates the largest transverse growth rate at --n-scan activity numbers A_s = L s0 / kappa
(kappa = kbar / b0, L = (N - 1) b0) over --activity-range, brackets its first zero crossing,
and refines it to relative accuracy 1e-6 (Illinois regula falsi). The
crossing eigenvalue says whether the bifurcation is simple (real) or Hopf (complex pair); its
eigenvector is the unstable mode, symmetric or antisymmetric about the centre for a free
filament. dA_c/dkbar and dA_c/db0 come by implicit differentiation.

CONFIG is a `jaxfil run` TOML file; its [filament] and [fluid] sections are used ([activity] is
replaced by the scan). Flags override it. The defaults are the paper's parameters (N = 32,
b0 = 4, k = 1, kbar = 0.4, eta = 1/6, a = 1, free ends).

With --json the last line of stdout is one JSON object with keys stresslet_threshold,
activity_threshold, unstable_mode ({kind, symmetry, shape}), eigenvalue ({real, imag}), all null
when no instability is found in the scanned range, plus activity_range, growth_rate (at the
threshold, or the largest one scanned), derivatives, and the filament's parameters.
"""


SWEEP_DESCRIPTION = """\
Run a parameter sweep: many `jaxfil run` members, on local worker processes or a Dask cluster.

SWEEP is a `jaxfil run` TOML file (the base configuration of every member) with a [sweep]
table:

  [sweep]
  output = "sweep"           # directory of the member files and the index sweep.json
  grid = { "activity.activity_number" = [100, 200, 400], "filament.n_beads" = [32, 64] }
  points = [ { "activity.activity_number" = 50, "filament.boundary" = "tethered" } ]
  name = "{filament.boundary}_N{filament.n_beads}_A{activity.activity_number:g}"  # optional
  settle = true              # continue members still aperiodic at their end ...
  t_max = 1.6e7              # ... doubling their duration up to t_max (default 16 t_final)
  window = 0.4               # fraction of the frames classified (widened while aperiodic)
  e_folds = 40; t_min = 1e6  # optional: first duration = e_folds e-foldings of the
                             # linear instability, within [t_min, t_max / 2]

Every combination of the grid is a member, then every point. Each member is one ordinary run
file (`<name>.h5`, continuations `<name>.cont<k>.h5`), written chunk by chunk; sweep.json lists
every member with its parameters, status (pending, complete, failed), error, and classified
state and observables, rewritten as each member finishes. A failed member is reported and the
others go on. After an interruption (even SIGKILL), --resume keeps every finished member,
resumes unfinished ones from their last chunk, and runs the rest.

Local workers (--workers, default one per core) are separate JAX processes, each pinned to its
share of the cores. With --scheduler ADDRESS the members are tasks of an existing Dask
distributed cluster (pip install 'jaxfil[cluster]'; the workers need jaxfil and the sweep
directory on a shared file system); a member whose worker is lost is started again elsewhere
and resumes from its last chunk. On SLURM, start the cluster with dask-jobqueue and pass its
scheduler address (see the README).

--plot draws state_diagram.png (each member's state against the swept keys, the period as
colour, speeds as labels) and conformations.png (late shapes) in the sweep directory.
"""


EXPORT_DESCRIPTION = """\
Write a `jaxfil run` trajectory in the formats viewers open.

  xyz  extended XYZ, all frames in one file (OVITO, ASE, VMD): each bead a particle of type X
       with properties filament and bead (its index along the filament); Time and frame on
       each frame's comment line; pbc="F F F" (unbounded fluid).
  vtk  legacy VTK POLYDATA (ParaView, VisIt): each filament a polyline through its beads, point
       data filament, bead, frame and time. With --per-frame, one file a frame, which ParaView
       opens as a time series; in one file all frames are overlaid (colour by time).

The run file itself is H5MD 1.1 (/particles/filament/position/value, time, step), which
MDAnalysis and other H5MD readers open without export.
"""


def _version() -> str:
    from . import __version__

    return __version__


def _add_cache_option(parser):
    parser.add_argument(
        "--no-compilation-cache",
        action="store_true",
        help="compile everything afresh: do not read or write JAX's persistent compilation "
        "cache (default: on, in ~/.cache/jaxfil/xla or $JAXFIL_COMPILATION_CACHE; "
        "JAXFIL_COMPILATION_CACHE=off turns it off too)",
    )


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
    _add_cache_option(run)

    st = sub.add_parser(
        "stability",
        help="activity threshold of the straight filament's bending instability",
        description=STABILITY_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    st.add_argument("config", nargs="?", metavar="CONFIG.toml", help="filament and fluid")
    st.add_argument("--n-beads", type=int, metavar="N", help="filament.n_beads (>= 3)")
    st.add_argument("--boundary", choices=("free", "tethered", "clamped"), help="filament.boundary")
    st.add_argument("--bond-length", type=float, metavar="B", help="filament.bond_length (> 0)")
    st.add_argument(
        "--spring-constant", type=float, metavar="K", help="filament.spring_constant (> 0)"
    )
    st.add_argument(
        "--bending-rigidity", type=float, metavar="KBAR", help="filament.bending_rigidity (> 0)"
    )
    st.add_argument("--viscosity", type=float, metavar="ETA", help="fluid.viscosity (> 0)")
    st.add_argument(
        "--fluid",
        choices=("unbounded", "wall"),
        help="fluid.fluid: the unbounded fluid or a no-slip wall at z = 0",
    )
    st.add_argument(
        "--no-hydrodynamics",
        action="store_true",
        help='local (Stokes) drag only: fluid.hydrodynamics = "local"',
    )
    st.add_argument(
        "--activity-range",
        type=float,
        nargs=2,
        metavar=("LOW", "HIGH"),
        default=(0.0, 1000.0),
        help="activity numbers A_s searched (default 0 1000)",
    )
    st.add_argument(
        "--n-scan", type=int, default=41, metavar="K", help="scan points bracketing it (>= 2)"
    )
    st.add_argument("--json", action="store_true", help="last line of stdout: one JSON object")
    _add_cache_option(st)
    st.add_argument(
        "--plot",
        metavar="FILE",
        help="draw the largest growth rates against A_s, with and without hydrodynamics",
    )

    fl = sub.add_parser(
        "flow",
        help="picture of the flow around a saved filament state",
        description=(
            "Draw the fluid flow (jaxfil's ActiveFilament.flow: Stokeslets of the bead forces "
            "and the constraint, active stresslets, Faxen-corrected) around one frame of a "
            "`jaxfil run` output file, on a plane through the filament: streamlines over "
            "log10 |v|, beads drawn to scale. The model is rebuilt from the configuration "
            "stored in the file."
        ),
    )
    fl.add_argument("path", metavar="OUT.h5", help="a jaxfil run output file")
    fl.add_argument(
        "--frame", type=int, default=-1, metavar="K", help="frame index (default -1, the last)"
    )
    fl.add_argument(
        "--plane",
        choices=("xy", "xz", "yz", "auto"),
        default="auto",
        help="the Cartesian plane drawn (auto: the one holding the conformation)",
    )
    fl.add_argument("--grid", type=int, default=150, metavar="N", help="grid points a side")
    fl.add_argument(
        "--output", "-o", metavar="PNG", help="picture path (default OUT_flow_K.png beside it)"
    )
    _add_cache_option(fl)
    cy = sub.add_parser(
        "cycle",
        help="the limit cycle near the end of a saved run: period, Floquet multipliers",
        description=(
            "Find the periodic orbit (beat, rotation) near a frame of a `jaxfil run` output "
            "file by Newton shooting (jaxfil.limit_cycle), starting from that frame and the "
            "period of the run's classification (or --period). Prints the period, the "
            "residual, the leading Floquet multipliers and the orbit's linear stability, and "
            "stores them in the file: the JSON attribute `limit_cycle` and the datasets "
            "`limit_cycle/positions` (N, 3), `limit_cycle/orbit` (256, N, 3: one period on "
            "a uniform phase grid) and `limit_cycle/multipliers` (K, 2: real, imag), with the "
            "cycle means (power, thrust, amplitude, swimming velocity, wave speed). A free "
            "filament's orbit is sought up to a rigid motion (a relative periodic orbit: it "
            "swims and turns while it beats) unless --relative no. Exit status 0 when an orbit "
            "is found, 1 when not (the reason is printed), 2 on bad input."
        ),
    )
    cy.add_argument("path", metavar="RUN.h5", help="a jaxfil run output file")
    cy.add_argument(
        "--frame", type=int, default=-1, metavar="K", help="starting frame (default -1, the last)"
    )
    cy.add_argument(
        "--period", type=float, metavar="T", help="period guess (default: the classification's)"
    )
    cy.add_argument(
        "--method", choices=("auto", "dense", "krylov"), default="auto", help="Newton route"
    )
    cy.add_argument(
        "--relative",
        choices=("auto", "yes", "no"),
        default="auto",
        help="periodic up to a rigid motion (default auto: yes for a free filament)",
    )
    cy.add_argument("--tol", type=float, default=1e-6, help="residual tolerance (length)")
    cy.add_argument("--rtol", type=float, default=1e-9, help="solver rtol (atol = rtol / 100)")
    cy.add_argument("--max-iterations", type=int, default=12, help="Newton iterations")
    cy.add_argument("--quiet", "-q", action="store_true", help="no line per Newton pass")
    cy.add_argument("--json", action="store_true", help="last line of stdout: one JSON object")
    _add_cache_option(cy)
    sw = sub.add_parser(
        "sweep",
        help="a parameter sweep of runs (local worker processes or a Dask cluster)",
        description=SWEEP_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sw.add_argument("sweep", metavar="SWEEP.toml", help="base configuration with a [sweep] table")
    sw.add_argument("--workers", type=int, metavar="N", help="local worker processes")
    sw.add_argument("--scheduler", metavar="ADDRESS", help="a Dask distributed scheduler")
    sw.add_argument("--resume", action="store_true", help="take up an existing sweep")
    sw.add_argument("--output", "-o", metavar="DIR", help="sweep directory (sweep.output)")
    sw.add_argument("--plot", action="store_true", help="draw the state diagram at the end")
    sw.add_argument(
        "--plot-only", action="store_true", help="draw from the files present; run nothing"
    )
    sw.add_argument("--quiet", "-q", action="store_true", help="no progress bar or messages")
    _add_cache_option(sw)

    ex = sub.add_parser(
        "export",
        help="a run's trajectory for viewers: extended XYZ (OVITO, ASE) or VTK (ParaView)",
        description=EXPORT_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ex.add_argument("path", metavar="RUN.h5", help="a jaxfil run output file")
    ex.add_argument("--format", "-f", choices=("xyz", "vtk"), required=True, help="file format")
    ex.add_argument(
        "--output", "-o", metavar="PATH", help="output file (default RUN.xyz or RUN.vtk)"
    )
    ex.add_argument(
        "--per-frame", action="store_true", help="one file a frame: STEM_00000.EXT, ..."
    )
    ex.add_argument(
        "--stride", type=int, default=1, metavar="K", help="every K-th frame (default 1)"
    )
    return parser


def _logger(command, quiet):
    """One-line messages on stderr that keep a tqdm progress bar intact (none when quiet)."""

    def log(message):
        if not quiet:
            from tqdm import tqdm

            tqdm.write(f"jaxfil {command}: {message}", file=sys.stderr)
            sys.stderr.flush()

    return log


def _sweep(args) -> int:
    from ._sweep import load_sweep, plot_sweep, sweep

    log = _logger("sweep", args.quiet)
    start = time.perf_counter()
    try:
        if args.workers is not None and args.workers < 1:
            raise ValueError(f"--workers must be >= 1; got {args.workers}.")
        if args.workers is not None and args.scheduler is not None:
            raise ValueError("--workers is for local workers; a --scheduler has its own.")
        directory = args.output or load_sweep(args.sweep)["sweep"]["output"]
        if not args.plot_only:
            index = sweep(
                args.sweep,
                workers=args.workers,
                scheduler=args.scheduler,
                resume=args.resume,
                output=directory,
                log=log,
                progress=not args.quiet,
            )
        if args.plot or args.plot_only:
            written = plot_sweep(directory)
            log("wrote " + ", ".join(str(p) for p in written))
    except (ValueError, RuntimeError) as e:
        print(f"jaxfil sweep: error: {e}", file=sys.stderr)
        return 2
    if args.plot_only:
        return 0
    failed = [m for m in index["members"] if m["status"] != "complete"]
    if not args.quiet:
        print(
            f"jaxfil sweep: {len(index['members']) - len(failed)} of {len(index['members'])} "
            f"members complete in {time.perf_counter() - start:.1f} s; index "
            f"{directory}/sweep.json"
        )
    for m in failed:
        print(f"jaxfil sweep: {m['name']}: {m['status']}: {m.get('error')}", file=sys.stderr)
    return 1 if failed else 0


def _export(args) -> int:
    from ._export import export_run

    try:
        written = export_run(
            args.path, args.format, args.output, per_frame=args.per_frame, stride=args.stride
        )
    except ValueError as e:
        print(f"jaxfil export: error: {e}", file=sys.stderr)
        return 2
    where = str(written[0]) if len(written) == 1 else f"{len(written)} files, {written[0]} ..."
    print(f"jaxfil export: wrote {where}")
    return 0


def _read_frame(path, frame):
    """`(config, t, frame, positions, attrs)` of frame `frame` (negative from the end) of a
    `jaxfil run` output file: the resolved configuration, all save times, the frame's index
    in [0, n_frames), its `(N, 3)` positions, and the file's attributes as a dict. Raises
    `ValueError` for a frame out of range or a file that is not a run output."""
    import tomllib

    import h5py

    from ._io import resolve_config

    try:
        with h5py.File(path, "r") as f:
            config = resolve_config(tomllib.loads(f.attrs["config"]))
            t, positions = f["t"][...], f["positions"]
            n_frames = positions.shape[0]
            if not -n_frames <= frame < n_frames:
                raise ValueError(f"--frame must be in [{-n_frames}, {n_frames - 1}]; got {frame}.")
            frame = frame % n_frames
            return config, t, frame, positions[frame], dict(f.attrs)
    except (OSError, KeyError) as e:
        raise ValueError(f"{str(path)!r} is not a jaxfil run output file ({e}).") from None


def _cycle(args) -> int:
    import json
    import pathlib

    import h5py
    import numpy as np

    from ._cycle_observables import cycle_observables
    from ._io import build
    from ._limit_cycle import limit_cycle

    path = pathlib.Path(args.path)
    try:
        config, t, frame, r, attrs = _read_frame(path, args.frame)
        classification = json.loads(attrs.get("classification", "{}"))
        if "suspension" in config:
            raise ValueError("`jaxfil cycle` takes single filaments; this run is a suspension.")
        period = args.period
        if period is None:
            period = classification.get("period")
            if period is None or not np.isfinite(period):
                raise ValueError(
                    f"the run is classified {classification.get('state', 'unclassified')!r}, "
                    "with no period; give one with --period."
                )
        fil, _ = build(config, positions=False)
        relative = {"yes": True, "no": False, "auto": fil.boundary == "free"}[args.relative]
        if relative and args.method == "krylov":
            raise ValueError("--relative needs --method dense or auto (use --relative no).")
        cycle = limit_cycle(
            fil,
            r,
            float(period),
            method="dense" if relative else args.method,
            relative=relative,
            tol=args.tol,
            rtol=args.rtol,
            atol=args.rtol * 1e-2,
            max_iterations=args.max_iterations,
            throw=False,
            verbose=not args.quiet,
        )
    except ValueError as e:
        print(f"jaxfil cycle: error: {e}", file=sys.stderr)
        return 2
    reasons = {
        0: "converged",
        1: "not converged within --max-iterations",
        2: "stationary state: no periodic orbit"
        + (" (a rigidly moving state, a relative equilibrium)" if relative else ""),
        3: "the period found is a multiple of the orbit's: give a shorter --period",
    }
    status = int(cycle.status)
    mult = np.asarray(cycle.multipliers)
    result = {
        "status": status,
        "status_text": reasons[status],
        "method": cycle.method,
        "start_frame": frame,
        "start_time": float(t[frame]),
        "period_guess": float(period),
        "period": float(cycle.period),
        "residual": float(cycle.residual),
        "iterations": int(cycle.iterations),
        "stable": bool(cycle.stable),
        "multipliers_abs": [float(m) for m in np.abs(mult[:12])],
        "relative": relative,
    }
    if relative:
        result["rotation_per_period"] = np.asarray(cycle.rigid_motion[:3]).tolist()
        result["translation_per_period"] = np.asarray(cycle.translation).tolist()
    if status == 0:
        obs = cycle_observables(fil, cycle)
        result.update(
            power=float(obs.power),
            thrust=float(obs.thrust),
            amplitude=float(obs.amplitude),
            velocity=np.asarray(obs.velocity).tolist(),
            angular_velocity=np.asarray(obs.angular_velocity).tolist(),
            wave_speed=float(obs.wave_speed),
        )
    with h5py.File(path, "a") as f:
        f.attrs["limit_cycle"] = json.dumps(result)
        group = f.require_group("limit_cycle")
        for name, value in (
            ("positions", np.asarray(cycle.positions)),
            ("orbit", np.asarray(cycle.orbit)),
            ("multipliers", np.stack([mult.real, mult.imag], axis=-1)),
        ):
            if name in group:
                del group[name]
            group[name] = value
    print(
        f"jaxfil cycle: {reasons[status]}: T = {result['period']:.8g} (guess "
        f"{result['period_guess']:.6g}), residual {result['residual']:.2e} after "
        f"{result['iterations']} Newton iterations ({cycle.method}"
        f"{', relative orbit' if relative else ''}); "
        f"{'stable' if result['stable'] else 'unstable'}; |multipliers| "
        f"{np.round(np.abs(mult[:8]), 6).tolist()}; wrote {path}"
    )
    if status == 0:
        print(
            f"jaxfil cycle: mean power {result['power']:.6g}, thrust {result['thrust']:.6g}, "
            f"tip amplitude {result['amplitude']:.4g}, |velocity| "
            f"{float(np.linalg.norm(result['velocity'])):.4g}, wave speed "
            f"{result['wave_speed']:.4g}"
        )
    if args.json:
        print(json.dumps(result))
    return 0 if status == 0 else 1


def _flow(args) -> int:
    import pathlib

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ._flowfield import plot_filament_flow
    from ._io import build

    path = pathlib.Path(args.path)
    try:
        config, t, frame, r, _ = _read_frame(path, args.frame)
        if "suspension" in config:
            raise ValueError("`jaxfil flow` draws single filaments; this run is a suspension.")
        fil, _ = build(config, positions=False)
        title = f"{fil.boundary} filament, N = {fil.n_beads}, t = {t[frame]:.4g} (frame {frame})"
        fig = plot_filament_flow(fil, r, plane=args.plane, n=args.grid, title=title)
    except ValueError as e:
        print(f"jaxfil flow: error: {e}", file=sys.stderr)
        return 2
    out = (
        pathlib.Path(args.output)
        if args.output
        else path.with_name(f"{path.stem}_flow_{frame}.png")
    )
    fig.savefig(out)
    plt.close(fig)
    print(f"jaxfil flow: wrote {out}")
    return 0


def _outputs(path, config, quiet):
    import h5py
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .plotting import animate, plot_conformations

    with h5py.File(path, "r") as f:
        t = f["t"][...]
        positions = f["positions"][: t.size]  # times are written last (`append`)
    if "suspension" in config:
        return _suspension_outputs(path, config, t, positions)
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


def _suspension_outputs(path, config, t, positions):
    import matplotlib.pyplot as plt

    from ._suspension import plot_suspension

    if not config["output"]["picture"]:
        return []
    m, n = positions.shape[1], positions.shape[2]
    title = f"{m} filaments of {n} beads, t = {t[-1]:.4g}"
    fig = plot_suspension(positions[-1], title=title)
    png = path.with_suffix(".png")
    fig.savefig(png)
    plt.close(fig)
    return [png]


def _run(args) -> int:
    from ._integrate import SolveError
    from ._io import load_config, resolve_config
    from ._run import resume, run

    log = _logger("run", args.quiet)

    start = time.perf_counter()
    try:
        with CompileTime() as compile_time:
            if args.resume:
                if args.config or args.output:
                    raise ValueError("--resume takes the configuration and path from the file.")
                path, config = resume(args.resume, progress=not args.quiet, log=log)
            else:
                config = load_config(args.config) if args.config else resolve_config()
                path, config = run(config, args.output, progress=not args.quiet, log=log)
        log(compile_time.summary())
        written = _outputs(path, config, args.quiet)
    except (ValueError, SolveError) as e:
        print(f"jaxfil run: error: {e}", file=sys.stderr)
        return 2
    if not args.quiet:
        names = ", ".join(str(p) for p in [path, *written])
        print(f"jaxfil run: done in {time.perf_counter() - start:.1f} s; wrote {names}")
    return 0


def _stability_config(args):
    from ._io import load_config, resolve_config

    config = load_config(args.config) if args.config else resolve_config()
    overrides = {
        ("filament", "n_beads"): args.n_beads,
        ("filament", "boundary"): args.boundary,
        ("filament", "bond_length"): args.bond_length,
        ("filament", "spring_constant"): args.spring_constant,
        ("filament", "bending_rigidity"): args.bending_rigidity,
        ("fluid", "viscosity"): args.viscosity,
        ("fluid", "hydrodynamics"): "local" if args.no_hydrodynamics else None,
        ("fluid", "fluid"): args.fluid,
    }
    for (section, key), value in overrides.items():
        if value is not None:
            config[section][key] = value
    if isinstance(config["activity"].get("stresslet"), list):
        config["activity"]["stresslet"] = 0.0  # replaced by the scan; keep the length check quiet
    return resolve_config(config)


def _stability_plot(config, activity_range, n_scan, threshold, path):
    import copy

    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ._io import build
    from ._stability import scan

    a_s = np.linspace(*activity_range, max(int(n_scan), 61))
    fig, ax = plt.subplots(figsize=(6.5, 4.2), dpi=120)
    scale = 0.0
    for hydro, style in (("full", "-"), ("local", "--")):
        cfg = copy.deepcopy(config)
        cfg["fluid"]["hydrodynamics"] = hydro
        f, _ = build(cfg)
        w = np.asarray(scan(f, a_s).eigenvalues.real)
        scale = max(scale, float(np.max(np.abs(w[:, 0]))))
        label = "hydrodynamic interactions" if hydro == "full" else "local drag only"
        for k in range(3):
            ax.plot(a_s, w[:, k], style, color=f"C{k}", lw=1.2, label=label if k == 0 else None)
    if np.isfinite(threshold.activity_number):
        ax.axvline(threshold.activity_number, color="k", lw=0.6, ls=":")
        ax.annotate(
            f"$A_c$ = {threshold.activity_number:.4g}",
            (threshold.activity_number, 0),
            xytext=(6, 6),
            textcoords="offset points",
        )
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_yscale("symlog", linthresh=1e-3 * scale)  # linear near zero, logarithmic beyond
    ax.set_xlabel(r"activity number $\mathcal{A}_s = L s_0/\kappa$")
    ax.set_ylabel(r"largest Re $\lambda$ (transverse)")
    ax.set_title(f"{f.boundary} filament, N = {f.n_beads}")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _stability(args) -> int:
    import json

    import numpy as np

    from ._io import build
    from ._stability import stability_threshold

    try:
        if args.n_scan < 2:
            raise ValueError(f"--n-scan must be >= 2; got {args.n_scan}.")
        config = _stability_config(args)
        fil, _ = build(config)
        lo, hi = args.activity_range
        with CompileTime() as compile_time:
            th = stability_threshold(fil, (lo, hi), n_scan=args.n_scan)
        print(f"jaxfil stability: {compile_time.summary()}", file=sys.stderr)
        if args.plot:
            _stability_plot(config, (lo, hi), args.n_scan, th, args.plot)
    except ValueError as e:
        print(f"jaxfil stability: error: {e}", file=sys.stderr)
        return 2
    found = bool(np.isfinite(th.activity_number))
    f = config["filament"]
    what = (
        f"{f['boundary']} filament, N = {f['n_beads']}, b0 = {f['bond_length']:g}, "
        f"k = {f['spring_constant']:g}, kbar = {f['bending_rigidity']:g}, "
        f"eta = {config['fluid']['viscosity']:g}, "
        f"hydrodynamics = {config['fluid']['hydrodynamics']}"
    )
    print(what)
    if found:
        lam = th.eigenvalue
        print(
            f"unstable beyond A_c = {th.activity_number:.8g} (s0_c = {th.stresslet:.8g}): "
            f"{th.kind} instability, "
            f"{'' if th.symmetry == 'none' else th.symmetry + ' '}mode, eigenvalue {lam.real:.3e} "
            f"{lam.imag:+.3e}i"
        )
        for name, value in th.derivatives.items():
            print(f"  {name} = {value:.6g}")
    else:
        print(
            f"no instability for A_s in [{lo:g}, {hi:g}]: largest growth rate {th.growth_rate:.3e}"
        )
    if args.plot:
        print(f"wrote {args.plot}")
    if args.json:
        report = {
            "stresslet_threshold": th.stresslet if found else None,
            "activity_threshold": th.activity_number if found else None,
            "unstable_mode": (
                {"kind": th.kind, "symmetry": th.symmetry, "shape": np.asarray(th.mode).tolist()}
                if found
                else None
            ),
            "eigenvalue": (
                {"real": th.eigenvalue.real, "imag": th.eigenvalue.imag} if found else None
            ),
            "activity_range": [lo, hi],
            "growth_rate": th.growth_rate,
            "derivatives": {k: float(v) for k, v in th.derivatives.items()},
            "filament": dict(config["filament"]),
            "fluid": dict(config["fluid"]),
        }
        print(json.dumps(report))
    return 0


def main(argv=None) -> int:
    """Entry point of the `jaxfil` console script."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    if getattr(args, "no_compilation_cache", False):
        # before the first compilation, when JAX decides whether the cache is used
        jax.config.update("jax_enable_compilation_cache", False)
    if args.command == "run":
        return _run(args)
    if args.command == "stability":
        return _stability(args)
    if args.command == "flow":
        return _flow(args)
    if args.command == "cycle":
        return _cycle(args)
    if args.command == "sweep":
        return _sweep(args)
    if args.command == "export":
        return _export(args)
    parser.error(f"unknown command {args.command!r}")  # pragma: no cover
    return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
