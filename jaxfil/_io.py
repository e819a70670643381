"""Run configuration (TOML), and trajectories on disk (HDF5, written in chunks, resumable)."""

import copy
import math
import pathlib
import re
import tomllib

import numpy as np

__all__ = ["DEFAULT_CONFIG", "load_config", "resolve_config", "config_to_toml"]

#: The built-in run: a free extensile filament at the paper's parameters, above the instability
#: threshold (A_s = 620), from a slightly perturbed straight shape; it buckles and becomes motile.
DEFAULT_CONFIG = {
    "filament": {
        "n_beads": 32,
        "bead_radius": 1.0,
        "bond_length": 4.0,
        "spring_constant": 1.0,
        "bending_rigidity": 0.4,
        "boundary": "free",
        "self_avoidance_strength": 1.0,
        "self_avoidance_range": 2.0,
    },
    "fluid": {
        "viscosity": 1.0 / 6.0,
        "temperature": 0.0,
        "hydrodynamics": "full",
        "faxen": True,
        "fluid": "unbounded",
        "wall_strength": 1.0,
    },
    "activity": {"stresslet": 0.5, "self_propulsion": 0.0, "tangential_force": 0.0},
    "initial": {"shape": "straight", "perturbation": 0.05, "seed": 0},
    "run": {
        "t_final": 3e5,
        "n_saves": 61,
        "rtol": 1e-6,
        "atol": 1e-8,
        "solver": "rodas5p",
        "chunks": 10,
        "seed": 0,
    },
    "output": {"path": "jaxfil-output/run.h5", "picture": True, "movie": True},
}

_POSITIVE = ("positive", None)
#: keys that also take a list of n_beads values (a per-bead profile)
_PROFILES = (("activity", "stresslet"), ("filament", "bending_rigidity"))
_NONNEG = ("nonnegative", None)
_FINITE = ("finite", None)
_SOLVER_NAMES = ("rodas5p", "kvaerno5", "kvaerno3", "tsit5", "dopri8", "euler")

#: section -> key -> (type, constraint); `None` in DEFAULT_CONFIG means "optional, no default".
_SCHEMA = {
    "filament": {
        "n_beads": (int, ("min", 3)),
        "bead_radius": (float, _POSITIVE),
        "bond_length": (float, _POSITIVE),
        "spring_constant": (float, _POSITIVE),
        "bending_rigidity": (float, _POSITIVE),  # or a list of n_beads floats
        "boundary": (str, ("choice", ("free", "tethered", "clamped"))),
        "self_avoidance_strength": (float, _NONNEG),
        "self_avoidance_range": (float, _POSITIVE),
        "clamp_direction": (list, ("vector3", None)),
    },
    "fluid": {
        "viscosity": (float, _POSITIVE),
        "temperature": (float, _NONNEG),
        "hydrodynamics": (str, ("choice", ("full", "local"))),
        "faxen": (bool, None),
        "fluid": (str, ("choice", ("unbounded", "wall"))),
        "wall_strength": (float, _NONNEG),
        "wall_range": (float, _POSITIVE),
    },
    "activity": {
        "stresslet": (float, _FINITE),  # or a list of n_beads floats
        "activity_number": (float, _FINITE),
        "self_propulsion": (float, _FINITE),
        "tangential_force": (float, _FINITE),
        "active_axis": (list, ("vector3", None)),
        "axis_curvature_scale": (float, _POSITIVE),
    },
    "initial": {
        "shape": (str, ("choice", ("straight", "arc", "helix"))),
        "perturbation": (float, _NONNEG),
        "seed": (int, ("min", 0)),
        "radius": (float, _POSITIVE),
        "pitch": (float, _NONNEG),
        "positions_file": (str, None),
        "height": (float, _POSITIVE),
    },
    "run": {
        "t_final": (float, _POSITIVE),
        "n_saves": (int, ("min", 2)),
        "rtol": (float, _POSITIVE),
        "atol": (float, _POSITIVE),
        "solver": (str, ("choice", _SOLVER_NAMES)),
        "chunks": (int, ("min", 1)),
        "seed": (int, ("min", 0)),
        "dt": (float, _POSITIVE),
        "root_find_kappa": (float, ("open_unit", None)),
        "root_find_max_steps": (int, ("min", 1)),
        "noise": (str, ("choice", ("cholesky", "lanczos"))),
        "lanczos_iterations": (int, ("min", 1)),
    },
    "output": {
        "path": (str, None),
        "picture": (bool, None),
        "movie": (bool, None),
        "length_unit": (str, ("unit", None)),
        "time_unit": (str, ("unit", None)),
    },
    # optional: present only when the run is a suspension of many copies of [filament]
    "suspension": {
        "n_filaments": (int, ("min", 1)),
        "spacing": (float, _POSITIVE),
        "seed": (int, ("min", 0)),
        "block_size": (int, ("min", 0)),
    },
}


#: the unit strings of the H5MD units module: an optional number, then unit factors
_UNIT = re.compile(
    r"(?:\d+(?:\.\d+)?(?:[eE][+-]?\d+)? )?[A-Za-z]+(?:[+-][1-9]\d*)?"
    r"(?: [A-Za-z]+(?:[+-][1-9]\d*)?)*"
)


def _check_value(where, value, kind, constraint):
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"`{where}` must be a number; got {value!r}.")
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f"`{where}` must be finite; got {value!r}.")
    elif kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"`{where}` must be an integer; got {value!r}.")
    elif kind is bool:
        if not isinstance(value, bool):
            raise ValueError(f"`{where}` must be true or false; got {value!r}.")
    elif kind is str:
        if not isinstance(value, str):
            raise ValueError(f"`{where}` must be a string; got {value!r}.")
    elif kind is list and not isinstance(value, list):
        raise ValueError(f"`{where}` must be an array; got {value!r}.")
    if constraint is None:
        return value
    name, arg = constraint
    if name == "positive" and not value > 0:
        raise ValueError(f"`{where}` must be > 0; got {value!r}.")
    if name == "nonnegative" and not value >= 0:
        raise ValueError(f"`{where}` must be >= 0; got {value!r}.")
    if name == "open_unit" and not 0 < value < 1:
        raise ValueError(f"`{where}` must be in (0, 1); got {value!r}.")
    if name == "min" and value < arg:
        raise ValueError(f"`{where}` must be >= {arg}; got {value!r}.")
    if name == "choice" and value not in arg:
        raise ValueError(f"`{where}` must be one of {list(arg)}; got {value!r}.")
    if name == "unit" and not _UNIT.fullmatch(value):
        raise ValueError(
            f"`{where}` must be an H5MD unit string: unit symbols with optional signed powers, "
            f'separated by spaces, after at most one number (e.g. "um", "s", "um+2 s-1", '
            f'"2.5 um"); got {value!r}.'
        )
    if name == "vector3":
        if len(value) != 3 or not all(isinstance(v, int | float) for v in value):
            raise ValueError(f"`{where}` must be an array of 3 numbers; got {value!r}.")
        value = [float(v) for v in value]
        if not all(math.isfinite(v) for v in value) or not any(value):
            raise ValueError(f"`{where}` must be finite and non-zero; got {value!r}.")
    return value


def resolve_config(user: dict | None = None) -> dict:
    """Merge a user configuration over `DEFAULT_CONFIG` and validate every key.

    Defaults that depend on other keys are derived from them unless the user set them:
    `run.chunks = min(10, run.n_saves - 1)`, `filament.self_avoidance_range = 2 bead_radius`,
    `run.solver = "euler"` when `fluid.temperature > 0` (`"tsit5"` for a suspension). An error
    that involves such a default says so. The result is a fixed point: resolving it again gives
    it back.

    **Raises:** `ValueError` naming `section.key` for an unknown section or key, a wrong type or
    a value out of range.
    """
    config = copy.deepcopy(DEFAULT_CONFIG)
    user = user or {}
    for section, entries in user.items():
        if section not in _SCHEMA:
            raise ValueError(f"unknown config section `[{section}]`; allowed: {list(_SCHEMA)}.")
        if not isinstance(entries, dict):
            raise ValueError(f"`[{section}]` must be a table of keys.")
        config.setdefault(section, {})
        for key, value in entries.items():
            if key not in _SCHEMA[section]:
                raise ValueError(
                    f"unknown config key `{section}.{key}`; allowed: {list(_SCHEMA[section])}."
                )
            kind, constraint = _SCHEMA[section][key]
            where = f"{section}.{key}"
            if (section, key) in _PROFILES and isinstance(value, list):
                value = [_check_value(where, v, float, constraint) for v in value]
            else:
                value = _check_value(where, value, kind, constraint)
            config[section][key] = value
    given = {(section, key) for section, entries in user.items() for key in entries}
    _derive_defaults(config, given)
    activity = user.get("activity", {})
    if "activity_number" in activity:
        if "stresslet" in activity:
            raise ValueError("give `activity.stresslet` or `activity.activity_number`, not both.")
        del config["activity"]["stresslet"]
    n = config["filament"]["n_beads"]
    for section, key in _PROFILES:
        value = config[section].get(key)
        if isinstance(value, list) and len(value) != n:
            raise ValueError(
                f"`{section}.{key}` must be a number or {n} numbers (one per bead); got "
                f"{len(value)}."
            )
    if config["fluid"]["temperature"] > 0 and config["run"]["solver"] != "euler":
        if "solver" in user.get("run", {}):
            raise ValueError('`run.solver` must be "euler" when `fluid.temperature` > 0.')
        config["run"]["solver"] = "euler"
    if config["fluid"]["temperature"] == 0 and config["run"]["solver"] == "euler":
        raise ValueError('`run.solver = "euler"` is for Brownian runs (`fluid.temperature` > 0).')
    if config["initial"]["shape"] == "straight":
        for key in ("radius", "pitch"):
            if key in config["initial"]:
                raise ValueError(f"`initial.{key}` applies to arc and helix shapes only.")
    if "suspension" in config:
        _resolve_suspension(config, user)
    run = config["run"]
    for key in ("root_find_kappa", "root_find_max_steps"):
        if key in run and run["solver"] not in ("kvaerno5", "kvaerno3"):
            raise ValueError(
                f"`run.{key}` applies to the solvers with a Newton root find (kvaerno5, "
                "kvaerno3) only; "
                f"the solver is {run['solver']!r}{_solver_origin(config, given)}."
            )
    if run["chunks"] > run["n_saves"] - 1:
        raise ValueError(
            f"`run.chunks` must be <= run.n_saves - 1 = {run['n_saves'] - 1} (a chunk holds at "
            f"least one saved interval); got {run['chunks']}."
        )
    for key in ("noise", "lanczos_iterations"):
        if key in run and config["fluid"]["temperature"] == 0:
            raise ValueError(
                f"`run.{key}` sets how the Brownian noise is formed: it applies only when "
                "`fluid.temperature` > 0."
            )
        if key in run and "suspension" in config:
            raise ValueError(f"`run.{key}` applies to single-filament runs, not suspensions.")
    if "lanczos_iterations" in run and run.get("noise") != "lanczos":
        raise ValueError('`run.lanczos_iterations` applies only with `run.noise = "lanczos"`.')
    if "dt" in run:
        if config["fluid"]["temperature"] == 0:
            raise ValueError(
                "`run.dt` is the Brownian step: it applies only when `fluid.temperature` > 0."
            )
        interval = run["t_final"] / (run["n_saves"] - 1)
        if run["dt"] > interval:
            raise ValueError(
                f"`run.dt` must be <= the save interval run.t_final / (run.n_saves - 1) = "
                f"{interval:.6g} (every saved frame is a step of the Euler-Maruyama chain); "
                f"got {run['dt']!r}."
            )
    return config


def _derive_defaults(config, given):
    """Defaults that depend on other keys, computed from them unless the user set them."""
    if ("run", "chunks") not in given:
        # never more chunks than saved intervals (a chunk holds at least one)
        config["run"]["chunks"] = min(DEFAULT_CONFIG["run"]["chunks"], config["run"]["n_saves"] - 1)
    if ("filament", "self_avoidance_range") not in given:
        # the WCA diameter sigma = 2a, as in `ActiveFilament`
        config["filament"]["self_avoidance_range"] = 2.0 * config["filament"]["bead_radius"]


def _solver_origin(config, given):
    """Why the solver is what it is, when the user did not choose it (for error messages)."""
    if ("run", "solver") in given:
        return ""
    if config["fluid"]["temperature"] > 0:
        return " (the default solver when `fluid.temperature` > 0; Brownian runs use euler)"
    if "suspension" in config:
        return " (the default solver of a `[suspension]` run; set `run.solver` to change it)"
    return " (the default)"


def _resolve_suspension(config, user):
    """Checks and defaults of a `[suspension]` run (free filaments on a lattice)."""
    sus = config["suspension"]
    if "n_filaments" not in sus:
        raise ValueError("`suspension.n_filaments` is required in a `[suspension]` section.")
    if config["filament"]["boundary"] != "free":
        raise ValueError('`filament.boundary` must be "free" in a suspension.')
    if config["initial"]["shape"] != "straight":
        raise ValueError(
            '`initial.shape` must be "straight" in a suspension (straight filaments on a lattice).'
        )
    sus.setdefault("seed", 0)
    user_run, user_out = user.get("run", {}), user.get("output", {})
    if config["fluid"]["temperature"] == 0 and "solver" not in user_run:
        # an implicit solver's Newton matrix would be the dense 3MN x 3MN Jacobian
        config["run"]["solver"] = "tsit5"
    if "movie" not in user_out:
        config["output"]["movie"] = False
    elif config["output"]["movie"]:
        raise ValueError("`output.movie` is not available for suspensions (the picture is).")


def load_config(path) -> dict:
    """Read a TOML file and return the resolved configuration (see `resolve_config`)."""
    path = pathlib.Path(path)
    try:
        with path.open("rb") as f:
            user = tomllib.load(f)
    except FileNotFoundError:
        raise ValueError(f"config file {str(path)!r} does not exist.") from None
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"config file {str(path)!r} is not valid TOML: {e}") from None
    config = resolve_config(user)
    positions_file = config["initial"].get("positions_file")
    if positions_file is not None and not pathlib.Path(positions_file).is_absolute():
        config["initial"]["positions_file"] = str((path.parent / positions_file).resolve())
    return config


def _toml_value(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")


def config_to_toml(config: dict) -> str:
    """The configuration as TOML text (round-trips through `tomllib` exactly)."""
    lines = []
    for section, entries in config.items():
        lines.append(f"[{section}]")
        lines.extend(f"{key} = {_toml_value(value)}" for key, value in entries.items())
        lines.append("")
    return "\n".join(lines)


def build(config: dict, positions: bool = True):
    """The model and initial positions of a resolved configuration: an `ActiveFilament` and
    `(N, 3)`, or with a `[suspension]` section a `Suspension` and `(M, N, 3)`. With
    `positions=False` the positions are `None` (and `initial.positions_file` is not read: a
    stored run's model can be rebuilt where its starting file is not)."""
    import jax.numpy as jnp

    from ._geometry import arc, helix, straight
    from ._model import ActiveFilament

    fil_cfg, fluid, act = config["filament"], config["fluid"], config["activity"]
    kwargs = {
        "n_beads": fil_cfg["n_beads"],
        "bead_radius": fil_cfg["bead_radius"],
        "bond_length": fil_cfg["bond_length"],
        "spring_constant": fil_cfg["spring_constant"],
        "bending_rigidity": jnp.asarray(fil_cfg["bending_rigidity"], jnp.float64),
        "viscosity": fluid["viscosity"],
        "boundary": fil_cfg["boundary"],
        "hydrodynamics": fluid["hydrodynamics"],
        "faxen": fluid["faxen"],
        "self_avoidance_strength": fil_cfg["self_avoidance_strength"],
        "self_avoidance_range": fil_cfg["self_avoidance_range"],
        "self_propulsion": act["self_propulsion"],
        "tangential_force": act["tangential_force"],
        "clamp_direction": fil_cfg.get("clamp_direction"),
        "fluid": fluid["fluid"],
        "wall_strength": fluid["wall_strength"],
        "wall_range": fluid.get("wall_range"),
        "active_axis": act.get("active_axis", (1.0, 0.0, 0.0)),
        "axis_curvature_scale": act.get("axis_curvature_scale"),
    }
    if "activity_number" in act:
        fil = ActiveFilament.from_activity_number(act["activity_number"], **kwargs)
    else:
        s0 = act["stresslet"]
        fil = ActiveFilament(**kwargs, stresslet=jnp.asarray(s0, jnp.float64))

    init = config["initial"]
    n, b0 = fil_cfg["n_beads"], fil_cfg["bond_length"]
    if "suspension" in config:
        return _build_suspension(config, fil, positions)
    if not positions:
        return fil, None
    if init.get("positions_file"):
        try:
            r0 = np.load(init["positions_file"])
        except (OSError, ValueError) as e:
            raise ValueError(f"`initial.positions_file` could not be read: {e}") from None
        if r0.shape != (n, 3) or not np.all(np.isfinite(r0)):
            raise ValueError(
                f"`initial.positions_file` must hold a finite array of shape ({n}, 3); "
                f"got shape {r0.shape}."
            )
        r0 = jnp.asarray(r0, jnp.float64)
    elif init["shape"] == "straight":
        r0 = straight(n, b0, perturbation=init["perturbation"], seed=init["seed"])
    elif init["shape"] == "arc":
        r0 = arc(n, b0, radius=init.get("radius", 10.0 * n * b0))
    else:
        r0 = helix(n, b0, radius=init.get("radius", 10.0), pitch=init.get("pitch", 40.0))
    if init["shape"] != "straight" and init["perturbation"] > 0 and not init.get("positions_file"):
        rng = np.random.default_rng(init["seed"])
        r0 = r0 + init["perturbation"] * jnp.asarray(rng.standard_normal((n, 3)))
    if fil.fluid == "wall" and not init.get("positions_file"):
        r0 = _place_at_wall(fil, r0, init.get("height"))
    return fil, r0


def _place_at_wall(fil, r0, height):
    """A shape built along +x from the origin, turned and lifted as the wall's rest shape
    (`jaxfil._stability._rest_shape`): its first bond along that shape's, its first bead at
    `height` (default `WALL_REST_HEIGHT` radii)."""
    import jax.numpy as jnp

    from ._hydro import _cross_matrix
    from ._stability import _rest_shape

    rest = _rest_shape(fil, height)
    d = np.asarray(rest[1] - rest[0])
    d = d / np.linalg.norm(d)
    ex = np.array([1.0, 0.0, 0.0])
    v, c = np.cross(ex, d), float(ex @ d)
    vx = np.asarray(_cross_matrix(v))  # Rodrigues: the rotation taking +x onto d
    rot = np.eye(3) + vx + vx @ vx / (1.0 + c) if c > -1.0 else np.diag([-1.0, -1.0, 1.0])
    return jnp.asarray((np.asarray(r0) - np.asarray(r0[0])) @ rot.T + np.asarray(rest[0]))


def _build_suspension(config, fil, positions):
    import jax.numpy as jnp

    from ._suspension import Suspension, lattice_suspension

    sus_cfg, init = config["suspension"], config["initial"]
    m, n = sus_cfg["n_filaments"], fil.n_beads
    sus = Suspension(fil, m, block_size=sus_cfg.get("block_size"))
    if not positions:
        return sus, None
    if init.get("positions_file"):
        try:
            r0 = np.load(init["positions_file"])
        except (OSError, ValueError) as e:
            raise ValueError(f"`initial.positions_file` could not be read: {e}") from None
        if r0.shape != (m, n, 3) or not np.all(np.isfinite(r0)):
            raise ValueError(
                f"`initial.positions_file` must hold a finite array of shape ({m}, {n}, 3) for "
                f"a suspension; got shape {r0.shape}."
            )
        return sus, jnp.asarray(r0, jnp.float64)
    clearance = 2.0 ** (1.0 / 6.0) * config["filament"]["self_avoidance_range"]
    try:
        r0 = lattice_suspension(
            m,
            n,
            config["filament"]["bond_length"],
            spacing=sus_cfg.get("spacing"),
            seed=sus_cfg["seed"],
            clearance=clearance,
            perturbation=init["perturbation"],
        )
    except ValueError as e:
        default = (n - 1) * config["filament"]["bond_length"] + clearance
        raise ValueError(
            f"`suspension.spacing` = {sus_cfg.get('spacing', default):.6g} is too small to place "
            f"{m} filaments without overlap ({e}); the default, contour length + WCA cut-off = "
            f"{default:.6g}, fits straight filaments in any orientation."
        ) from None
    return sus, r0


def chunk_edges(n_saves: int, chunks: int) -> list[int]:
    """Save indices at which chunks start and end: `chunks + 1` increasing ints, 0 to T - 1."""
    return [round(i * (n_saves - 1) / chunks) for i in range(chunks + 1)]
