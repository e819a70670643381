"""Parameter sweeps: every member an ordinary `jaxfil.run` file, executed by local worker
processes or by the workers of a Dask cluster, with a resumable index.

A sweep file is a `jaxfil run` configuration (the base every member starts from) plus a
`[sweep]` table naming the keys to vary. Members are independent: one member's failure is
recorded and the others go on; a killed sweep loses no finished member, and a member that was
running resumes from its last chunk on disk (`jaxfil.resume`).
"""

import copy
import json
import math
import os
import pathlib
import time
import tomllib
import types

import numpy as np

from ._io import _SCHEMA, resolve_config

__all__ = [
    "load_sweep",
    "sweep_members",
    "run_member",
    "read_member",
    "sweep",
    "read_sweep",
    "plot_sweep",
]

INDEX = "sweep.json"
# what `[sweep]` holds, with the default of each optional key
_SWEEP_DEFAULTS = {
    "output": "sweep",
    "grid": {},
    "points": [],
    "name": None,
    "settle": True,
    "t_max": None,
    "window": 0.4,
    "e_folds": None,
    "t_min": None,
}


def _flatten(table, prefix=""):
    """`{"a": {"b": 1}}` -> `{"a.b": 1}` (TOML's dotted keys and nested tables alike)."""
    out = {}
    for key, value in table.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, name + "."))
        else:
            out[name] = value
    return out


def _check_key(key, where):
    section, _, name = key.partition(".")
    if not name or "." in name:
        raise ValueError(
            f"`{where}`: swept keys are `section.key` (e.g. `activity.activity_number`); got "
            f"`{key}`."
        )
    if section == "output" or section == "suspension":
        raise ValueError(f"`{where}`: `{key}` cannot be swept (each member has its own output).")
    if section not in _SCHEMA or name not in _SCHEMA[section]:
        raise ValueError(f"`{where}`: unknown configuration key `{key}`.")


def load_sweep(source) -> dict:
    """Read and check a sweep: a TOML file path, or the same as a dict.

    **Arguments:** `source`: the path of a sweep file, or a dict with the `jaxfil run` sections
    and a `sweep` table:

    - `output` (str, default `"sweep"`): the directory of the member files and the index,
      relative to the working directory.
    - `grid` (table of `section.key = [values]`): every combination is a member.
    - `points` (list of tables of `section.key = value`): further members, one each.
    - `name` (str, optional): a template for member file names, e.g.
      `"{filament.boundary}_N{filament.n_beads}_A{activity.activity_number:g}"` (any
      configuration key of the member); default: the swept keys and values joined.
    - `settle` (bool, default true): continue a member whose state is still aperiodic at its
      end from its last frame, doubling its duration, up to `t_max` (deterministic runs only).
    - `t_max` (> 0, default 16 `run.t_final`): the longest duration of a member.
    - `window` (in (0, 1), default 0.4): the fraction of the frames classified (widened to 0.5,
      0.6, 0.7 while the state is aperiodic: a transient in the window can only spoil a steady
      or periodic call).
    - `e_folds` and `t_min` (> 0, optional, both or neither): each member's first duration is
      `e_folds` e-foldings of the straight filament's linear instability at its parameters,
      within `[t_min, t_max / 2]` (`t_max / 2` when it is stable), instead of `run.t_final`.

    **Returns:** `{"base": dict, "sweep": dict}` with the `[sweep]` defaults filled in and the
    swept keys flattened to `section.key`.

    **Raises:** `ValueError` naming the key for an unknown, malformed or empty sweep.
    """
    if isinstance(source, dict):
        raw = copy.deepcopy(source)
    else:
        path = pathlib.Path(source)
        try:
            raw = tomllib.loads(path.read_text())
        except FileNotFoundError:
            raise ValueError(f"sweep file {str(path)!r} not found.") from None
        except tomllib.TOMLDecodeError as e:
            raise ValueError(f"sweep file {str(path)!r} is not valid TOML: {e}") from None
    if "sweep" not in raw or not isinstance(raw["sweep"], dict):
        raise ValueError("a sweep file needs a `[sweep]` table (the keys to vary).")
    spec = raw.pop("sweep")
    unknown = set(spec) - set(_SWEEP_DEFAULTS)
    if unknown:
        raise ValueError(
            f"unknown key(s) {sorted(f'sweep.{k}' for k in unknown)}; allowed: "
            f"{[f'sweep.{k}' for k in _SWEEP_DEFAULTS]}."
        )
    spec = {**copy.deepcopy(_SWEEP_DEFAULTS), **spec}
    if not isinstance(spec["grid"], dict):
        raise ValueError("`sweep.grid` must be a table of `section.key = [values]`.")
    grid = _flatten(spec["grid"])
    for key, values in grid.items():
        _check_key(key, "sweep.grid")
        if not isinstance(values, list) or not values:
            raise ValueError(f"`sweep.grid.{key}` must be a non-empty list of values.")
    if not isinstance(spec["points"], list) or not all(isinstance(p, dict) for p in spec["points"]):
        raise ValueError("`sweep.points` must be a list of tables of `section.key = value`.")
    points = [_flatten(p) for p in spec["points"]]
    for i, p in enumerate(points):
        if not p:
            raise ValueError(f"`sweep.points[{i}]` is empty.")
        for key in p:
            _check_key(key, f"sweep.points[{i}]")
    if not grid and not points:
        raise ValueError("the sweep has no members: give `sweep.grid` or `sweep.points`.")
    spec["grid"], spec["points"] = grid, points
    if not isinstance(spec["output"], str) or not spec["output"]:
        raise ValueError("`sweep.output` must be a directory name.")
    if spec["name"] is not None and not isinstance(spec["name"], str):
        raise ValueError("`sweep.name` must be a string template.")
    if not isinstance(spec["settle"], bool):
        raise ValueError("`sweep.settle` must be true or false.")
    for key in ("t_max", "e_folds", "t_min"):
        value = spec[key]
        if value is not None and (
            isinstance(value, bool) or not isinstance(value, int | float) or not value > 0
        ):
            raise ValueError(f"`sweep.{key}` must be a number > 0; got {value!r}.")
    if (spec["e_folds"] is None) != (spec["t_min"] is None):
        raise ValueError("give `sweep.e_folds` and `sweep.t_min` together, or neither.")
    w = spec["window"]
    if isinstance(w, bool) or not isinstance(w, int | float) or not 0 < w < 1:
        raise ValueError(f"`sweep.window` must be in (0, 1); got {w!r}.")
    if "suspension" in raw:
        raise ValueError("sweeps of `[suspension]` runs are not supported.")
    base = resolve_config(raw)  # the base itself must be a valid run
    del base  # members are resolved one by one (their own derived defaults)
    return {"base": raw, "sweep": spec}


def _set(config, key, value):
    section, _, name = key.partition(".")
    config.setdefault(section, {})[name] = value
    if key == "activity.activity_number":
        config["activity"].pop("stresslet", None)
    if key == "activity.stresslet":
        config["activity"].pop("activity_number", None)


def _format_value(value):
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, list):
        return "-".join(_format_value(v) for v in value)
    if isinstance(value, str) and "/" in value:
        return pathlib.PurePath(value).name  # a file: its name
    return str(value)


def _default_name(parameters):
    return "_".join(f"{k.split('.')[1]}-{_format_value(v)}" for k, v in parameters.items())


def _template_name(template, config):
    sections = {s: types.SimpleNamespace(**entries) for s, entries in config.items()}
    try:
        return template.format(**sections)
    except (AttributeError, KeyError, IndexError, ValueError) as e:
        raise ValueError(f"`sweep.name` template {template!r} cannot be filled: {e}") from None


def sweep_members(loaded) -> list[dict]:
    """The members of a sweep (`load_sweep`'s result), in order: the grid's combinations (its
    first key varying slowest), then the points.

    **Returns:** a list of dicts `{"name", "parameters" (section.key -> value), "config"
    (the member's resolved run configuration)}`.

    **Raises:** `ValueError` naming the member for a configuration that is not a valid run,
    or for two members with the same name.
    """
    import itertools

    base, spec = loaded["base"], loaded["sweep"]
    combos = []
    if spec["grid"]:
        keys = list(spec["grid"])
        combos = [
            dict(zip(keys, values, strict=True))
            for values in itertools.product(*spec["grid"].values())
        ]
    combos += [dict(p) for p in spec["points"]]
    members, seen = [], {}
    for parameters in combos:
        config = copy.deepcopy(base)
        for key, value in parameters.items():
            _set(config, key, value)
        config.setdefault("output", {}).update(picture=False, movie=False)
        label = ", ".join(f"{k} = {v!r}" for k, v in parameters.items())
        try:
            resolved = resolve_config(config)
        except ValueError as e:
            raise ValueError(f"sweep member ({label}): {e}") from None
        if spec["name"] is None:
            name = _default_name(parameters)
        else:
            name = _template_name(spec["name"], resolved)
        name = name.replace("/", "-").replace(" ", "")
        if name in seen:
            raise ValueError(
                f"sweep members ({seen[name]}) and ({label}) have the same name {name!r}: "
                "give `sweep.name` a template that tells them apart."
            )
        seen[name] = label
        members.append({"name": name, "parameters": parameters, "config": resolved})
    return members


# -- one member ---------------------------------------------------------------------------------


def _segment(directory, name, k):
    """Segment `k` of a member: 0 is the run from its initial shape, `k >= 1` continuations."""
    return directory / (f"{name}.h5" if k == 0 else f"{name}.cont{k}.h5")


def _status(path):
    import h5py

    if not path.exists():
        return None
    try:
        with h5py.File(path, "r") as f:
            return str(f.attrs["status"])
    except (OSError, KeyError):
        return "unreadable"


def read_member(directory, name):
    """A member's frames: its complete segments joined end to end (each continuation starts
    at its parent's last frame), times counted from the member's start.

    **Returns:** `(t (T,), positions (T, N, 3), totals)` with `totals` the dict
    `{"num_steps", "wall_time_s", "segments"}`; `(None, None, None)` if no segment is complete.
    """
    import h5py

    directory = pathlib.Path(directory)
    ts, ps, offset = [], [], 0.0
    totals = {"num_steps": 0, "wall_time_s": 0.0, "segments": 0}
    k = 0
    while _status(_segment(directory, name, k)) == "complete":
        with h5py.File(_segment(directory, name, k), "r") as f:
            t = f["t"][...]
            pos = f["positions"][: t.size]  # times are written last
            totals["num_steps"] += int(f.attrs["num_steps"])
            totals["wall_time_s"] += float(f.attrs["wall_time_s"])
        skip = 0 if k == 0 else 1
        ts.append(t[skip:] + offset)
        ps.append(pos[skip:])
        offset += float(t[-1])
        k += 1
    if not ts:
        return None, None, None
    totals["segments"] = k
    return np.concatenate(ts), np.concatenate(ps), totals


def _settled_state(fil, t, positions, window):
    """The state on the last `window` of the frames, widened to 0.5, 0.6, 0.7 while aperiodic.
    Returns `(Classification, window used)`."""
    from ._classify import classify
    from ._observables import bead_velocities

    v = bead_velocities(fil, positions)
    for w in [window] + [x for x in (0.5, 0.6, 0.7) if x > window]:
        c = classify(t, positions, v, boundary=fil.boundary, window=w)
        if c.state != "aperiodic":
            break
    return c, w


def _first_duration(config, e_folds, t_min, t_max):
    """`e_folds` e-foldings of the straight filament's instability, within [t_min, t_max/2]."""
    import jax.numpy as jnp

    from ._io import build
    from ._stability import scan

    fil, _ = build(config, positions=False)
    a_s = float(jnp.mean(fil.stresslet)) * float(fil.contour_length) / float(fil.kappa)
    rate = float(scan(fil, np.array([a_s])).eigenvalues[0, 0].real)
    if not rate > 0:
        return float(t_max / 2)
    return float(np.clip(e_folds / rate, t_min, t_max / 2))


# the run keys that make a run what it is (the chunking and the chord-Newton stopping rule
# only change how it is computed)
_RUN_KEYS = ("t_final", "n_saves", "rtol", "atol", "solver", "seed", "dt", "noise",
             "lanczos_iterations")  # fmt: skip


def _differences(stored, wanted, check_t_final=True):
    """How two resolved configurations differ as runs: the filament and its initial shape as
    built (so that equivalent spellings, e.g. a default written out, agree), and the run keys
    that define the run; `[]` when they are the same run."""
    import equinox as eqx

    from ._io import build

    out = []
    fil_a, r_a = build(stored)
    fil_b, r_b = build(wanted)
    if not eqx.tree_equal(fil_a, fil_b):
        out.append("the filament model")
    if np.shape(r_a) != np.shape(r_b) or not np.array_equal(np.asarray(r_a), np.asarray(r_b)):
        out.append("the initial positions")
    for key in _RUN_KEYS:
        if key == "t_final" and not check_t_final:
            continue
        if stored["run"].get(key) != wanted["run"].get(key):
            out.append(f"run.{key}")
    return out


def run_member(spec: dict) -> dict:
    """Run one sweep member to the end, or take it up where it stopped; never raises.

    **Arguments:** `spec`, a dict: `name`, `directory` (str), `config` (the member's resolved
    run configuration), and the sweep's `settle`, `t_max`, `window`, `e_folds`, `t_min`.

    Segment 0 (`<name>.h5`) is a `jaxfil.run` of the configuration (first resumed if it is
    on disk but unfinished; an existing file must hold this member's configuration). While
    `settle` is set, the run is deterministic, the state of the joined segments is
    aperiodic and the member is shorter than `t_max`, it is continued from its last frame for
    as long again (or up to `t_max`), each continuation a run file of its own,
    `<name>.cont<k>.h5`, started from `<name>.cont<k>.initial.npy`, saving at the same
    interval in chunks of the same length.

    **Returns:** the member's record: `name`, `status` (`"complete"` or `"failed"`), `error`
    (the message of a failure, else None), `settled` (whether the last state is not
    aperiodic), `state` and the `jaxfil.classify` observables, `window_fraction`, `t_final`
    (its whole duration), `segments`, `num_steps`, `wall_time_s`, `bending_mode_rms` (the rms
    amplitudes of `jaxfil.bending_modes` 1 to min(6, N - 2) over the classified window),
    `dominant_mode`, `boundary`, and `resumed`: the segments taken up where a run had
    stopped, with the frames they held (`[{"segment", "frames_on_disk"}]`).
    """
    from ._h5md import read_run
    from ._io import build
    from ._run import resume, run

    name, directory = spec["name"], pathlib.Path(spec["directory"])
    record = {"name": name, "status": "failed", "error": None}
    start = time.perf_counter()
    try:
        config = copy.deepcopy(spec["config"])
        t_max = spec["t_max"] or 16.0 * config["run"]["t_final"]
        brownian = config["fluid"]["temperature"] > 0
        first = _segment(directory, name, 0)
        state = _status(first)
        if state == "unreadable":
            raise ValueError(f"{str(first)!r} exists but is not a readable run file.")
        if state is None and spec["e_folds"] is not None:
            config["run"]["t_final"] = _first_duration(
                config, spec["e_folds"], spec["t_min"], t_max
            )
            config = resolve_config(config)
        if state is not None:
            stored = read_run(first).config
            # with e_folds, the duration was chosen when the member started
            differ = _differences(stored, config, check_t_final=spec["e_folds"] is None)
            if differ:
                raise ValueError(
                    f"{str(first)!r} holds another run (it differs in {differ}): move it away "
                    "or change `sweep.output`."
                )
        directory.mkdir(parents=True, exist_ok=True)
        resumed = record["resumed"] = []
        fil, _ = build(config, positions=False)
        record["boundary"] = fil.boundary
        k = 0
        while True:
            path = _segment(directory, name, k)
            state = _status(path)
            if state == "running":
                import h5py

                with h5py.File(path, "r") as f:
                    on_disk = int(f["t"].shape[0])
                resumed.append({"segment": k, "frames_on_disk": on_disk})
                resume(path)
            elif state == "unreadable":
                raise ValueError(f"{str(path)!r} exists but is not a readable run file.")
            elif state is None:
                if k == 0:
                    run(config, path)
                else:
                    # the joined segments' state: the member's, if it is not continued
                    t, pos, totals = read_member(directory, name)
                    c, used = _settled_state(fil, t, pos, spec["window"])
                    dt = float(t[1] - t[0])
                    frames = int(round(min(t[-1], t_max - t[-1]) / dt))
                    if not spec["settle"] or brownian or c.state != "aperiodic" or frames < 1:
                        break
                    initial = path.with_suffix(".initial.npy")
                    np.save(initial, pos[-1])
                    cont = copy.deepcopy(config)
                    cont["initial"] = {"positions_file": str(initial)}
                    if "height" in config["initial"]:
                        cont["initial"]["height"] = config["initial"]["height"]
                    cont["run"].update(t_final=frames * dt, n_saves=frames + 1)
                    # chunks as long as the first segment's: its compiled solves serve again
                    per = (config["run"]["n_saves"] - 1) / config["run"]["chunks"]
                    cont["run"]["chunks"] = max(1, min(frames, round(frames / per)))
                    run(resolve_config(cont), path)
            k += 1
        # the loop ends only where the joined segments were classified, just above
        from ._observables import bending_modes

        late = pos[int(np.floor((1 - used) * (t.size - 1))) :]
        n_modes = min(6, late.shape[1] - 2)
        rms = np.sqrt(np.mean(bending_modes(late, n_modes=n_modes) ** 2, axis=0))
        record.update(c.as_dict())
        record.update(
            status="complete",
            settled=c.state != "aperiodic",
            window_fraction=used,
            t_final=float(t[-1]),
            bending_mode_rms=[float(x) for x in rms],
            dominant_mode=int(np.argmax(rms) + 1),
            **totals,
        )
    except Exception as e:  # a member's failure is its record, not the sweep's end
        record["error"] = f"{type(e).__name__}: {e}"
    record["seconds"] = time.perf_counter() - start
    return _plain(record)


def _plain(value):
    """JSON-ready: NaN and infinities as None, numpy scalars as Python numbers."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


# -- executing a sweep --------------------------------------------------------------------------


def _worker_init(cores):
    """Pin a local worker to its share of the cores before JAX starts its thread pool, and
    make it exit when the sweep that started it dies (however it is killed), so that a
    resumed sweep never shares a member file with an orphaned worker."""
    import threading

    share = cores.get()
    if share and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, share)
    parent = os.getppid()

    def watch():
        while True:
            time.sleep(0.5)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def _run_local(specs, workers, on_done):
    import concurrent.futures
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")  # a fresh JAX in every worker
    available = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    cores = ctx.Queue()
    per = max(1, len(available) // workers) if available else 0
    for w in range(workers):
        share = available[w * per : (w + 1) * per] if per and len(available) >= workers else []
        cores.put(share)
    with concurrent.futures.ProcessPoolExecutor(
        max_workers=workers, mp_context=ctx, initializer=_worker_init, initargs=(cores,)
    ) as pool:
        futures = {pool.submit(run_member, s): s for s in specs}
        try:
            for fut in concurrent.futures.as_completed(futures):
                try:
                    record = fut.result()
                except Exception as e:  # the worker process died
                    record = _lost(futures[fut], e)
                on_done(record)
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise


def _run_dask(specs, address, on_done):
    try:
        from distributed import Client, as_completed
    except ImportError:  # pragma: no cover - exercised without the extra
        raise RuntimeError(
            "`--scheduler` runs the sweep on a Dask cluster and needs dask.distributed: "
            "pip install 'jaxfil[cluster]'."
        ) from None
    with Client(address) as client:
        # pure=False: a resubmitted member is run again (it resumes from its files); retries:
        # a member whose worker was lost is started elsewhere and resumes from its last chunk
        futures = {
            client.submit(run_member, s, key=f"jaxfil-{s['name']}-{time.time_ns()}", retries=3): s
            for s in specs
        }
        for fut in as_completed(futures):
            try:
                record = fut.result()
            except Exception as e:  # e.g. KilledWorker after the retries
                record = _lost(futures[fut], e)
            on_done(record)


def _lost(spec, error):
    return {
        "name": spec["name"],
        "status": "failed",
        "error": f"the worker running it was lost ({type(error).__name__}: {error})",
    }


def _write_index(directory, index):
    tmp = directory / (INDEX + ".tmp")
    tmp.write_text(json.dumps(index, indent=1))
    os.replace(tmp, directory / INDEX)  # atomic: a kill never leaves half an index


def read_sweep(directory) -> dict:
    """The index of the sweep in `directory` (`sweep.json`): `{"keys", "members": [...]}`,
    each member its `run_member` record plus `parameters` (`"status": "pending"` until run).

    **Raises:** `ValueError` if there is no index.
    """
    path = pathlib.Path(directory) / INDEX
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"no sweep index {str(path)!r}: run the sweep first.") from None


def sweep(source, *, workers=None, scheduler=None, resume=False, output=None, log=None,
          progress=False) -> dict:  # fmt: skip
    """Run every member of a sweep and write its index.

    **Arguments:**

    - `source`: a sweep file path or dict (see `load_sweep`).
    - `workers`: local worker processes (default: one per core, at most one per member); each
      is its own JAX process pinned to its share of the cores.
    - `scheduler`: the address of a Dask distributed scheduler (e.g. `"tcp://host:8786"`);
      members are then its tasks, run on its workers (which need jaxfil, and the sweep
      directory on a shared file system). A member whose worker is lost is started again
      elsewhere and resumes from its last chunk.
    - `resume`: take up a sweep whose directory exists: complete members are kept, unfinished
      ones resumed, failed and missing ones run. Without it, an existing index is an error.
    - `output`: the sweep directory (default `sweep.output`).
    - `log`: called with one line per finished member; `progress`: a tqdm bar over members.

    **Returns:** the index (`read_sweep`'s dict).

    **Raises:** `ValueError` for a bad sweep or an existing sweep without `resume`.
    """
    loaded = load_sweep(source)
    spec = loaded["sweep"]
    members = sweep_members(loaded)
    directory = pathlib.Path(output or spec["output"])
    previous = {}
    if (directory / INDEX).exists():
        if not resume:
            raise ValueError(
                f"{str(directory)!r} already holds a sweep: pass --resume (`resume=True`) to "
                "take it up, or choose another `sweep.output`."
            )
        previous = {m["name"]: m for m in read_sweep(directory)["members"]}
    directory.mkdir(parents=True, exist_ok=True)
    keys = list(dict.fromkeys(k for m in members for k in m["parameters"]))
    records = {}
    for m in members:
        old = previous.get(m["name"])
        if old is not None and old.get("status") == "complete":
            records[m["name"]] = old
        else:
            records[m["name"]] = {"name": m["name"], "status": "pending"}
        records[m["name"]]["parameters"] = m["parameters"]
    source_text = None if isinstance(source, dict) else pathlib.Path(source).read_text()
    index = {"keys": keys, "source": source_text, "members": list(records.values())}

    def save():
        index["members"] = [records[m["name"]] for m in members]
        _write_index(directory, index)

    save()
    todo = [
        {
            "name": m["name"],
            "directory": str(directory),
            "config": m["config"],
            **{k: spec[k] for k in ("settle", "t_max", "window", "e_folds", "t_min")},
        }
        for m in members
        if records[m["name"]]["status"] != "complete"
    ]
    if log is not None and len(todo) < len(members):
        log(f"{len(members) - len(todo)} of {len(members)} members already complete")
    bar = None
    if progress and todo:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), desc="jaxfil sweep", unit="member")

    def on_done(record):
        record["parameters"] = records[record["name"]]["parameters"]
        records[record["name"]] = record
        save()
        if log is not None:
            if record["status"] == "complete":
                line = f"{record['name']}: {record['state']}"
                if record.get("period") is not None:
                    line += f", period {record['period']:.4g}"
                if not record["settled"]:
                    line += f" (not settled at t = {record['t_final']:.4g})"
            else:
                line = f"{record['name']}: FAILED: {record['error']}"
            log(line + f" [{record.get('seconds', 0.0):.0f} s]")
        if bar is not None:
            bar.update(1)

    try:
        if todo:
            if scheduler is not None:
                _run_dask(todo, scheduler, on_done)
            else:
                n = workers or (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                                else os.cpu_count() or 1)  # fmt: skip
                if n < 1:
                    raise ValueError(f"`workers` must be >= 1; got {n}.")
                _run_local(todo, min(n, len(todo)), on_done)
    finally:
        if bar is not None:
            bar.close()
    return index


# -- pictures -----------------------------------------------------------------------------------

_MARKERS = {
    "stationary": ("s", "0.6"),
    "translating": (">", "C0"),
    "rotating": ("o", "C1"),
    "translating and rotating": ("D", "C2"),
    "oscillating": ("*", "C3"),
    "aperiodic": ("x", "k"),
    "failed": ("X", "r"),
    "pending": ("$?$", "m"),
}


def _axes_of(index):
    """The swept key on the x axis (the activity if it is swept, else the first numeric key
    with several values) and the others, whose value combinations are the rows."""
    members = index["members"]
    keys = index["keys"]

    def values(k):
        return [m["parameters"].get(k) for m in members]

    numeric = [
        k
        for k in keys
        if all(isinstance(v, int | float) and not isinstance(v, bool) for v in values(k))
        and len(set(values(k))) > 1
    ]
    for preferred in ("activity.activity_number", "activity.stresslet"):
        if preferred in numeric:
            return preferred, [k for k in keys if k != preferred]
    if numeric:
        return numeric[0], [k for k in keys if k != numeric[0]]
    return None, keys


def _row_label(member, row_keys):
    return ", ".join(f"{k.split('.')[1]} = {_format_value(member['parameters'].get(k))}"
                     for k in row_keys) or "all"  # fmt: skip


def plot_sweep(directory, *, suffix=""):
    """Draw a sweep's state diagram and a grid of its members' late shapes.

    The diagram has a marker for each member's classified state (`jaxfil.classify` labels;
    failed and pending members too) at its swept values: the activity (or the first numeric
    swept key) across, the combinations of the other keys as rows; its colour is the period
    of periodic states (the beat period, or `2 pi / |Omega|` of a rotation), and translating
    members are labelled with their speed. The grid shows six late frames of each finished
    member in the plane that fits them best (about the pivot for pinned filaments, about the
    centre of mass for free ones), each row's members in order of their x value.

    **Returns:** the paths written, `state_diagram<suffix>.png` and
    `conformations<suffix>.png` in `directory`.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ._observables import best_fit_plane

    directory = pathlib.Path(directory)
    index = read_sweep(directory)
    members = index["members"]
    x_key, row_keys = _axes_of(index)
    rows = list(dict.fromkeys(_row_label(m, row_keys) for m in members))
    if x_key is None:
        xs = list(dict.fromkeys(m["name"] for m in members))
    else:
        xs = sorted({m["parameters"][x_key] for m in members})

    def x_of(m):
        return m["parameters"][x_key] if x_key is not None else xs.index(m["name"])

    def label(m):
        return m.get("state") if m.get("status") == "complete" else m.get("status")

    def period(m):
        if label(m) == "oscillating" and m.get("period"):
            return m["period"]
        if label(m) in ("rotating", "translating and rotating") and m.get("angular_speed"):
            return 2 * np.pi / m["angular_speed"]
        return None

    fig, ax = plt.subplots(figsize=(7.5, 1.9 + 0.7 * len(rows)), dpi=130)
    periods = [p for p in map(period, members) if p]
    norm = matplotlib.colors.LogNorm(min(periods), max(periods) * 1.0001) if periods else None
    for m in members:
        y = rows.index(_row_label(m, row_keys))
        marker, colour = _MARKERS.get(label(m), ("$?$", "m"))
        p = period(m)
        if p is not None:
            colour = plt.cm.viridis(norm(p))
        ax.scatter(x_of(m), y, marker=marker, color=colour, s=110, edgecolors="k", linewidths=0.4)
        if label(m) in ("translating", "translating and rotating") and m.get("speed"):
            ax.annotate(f"{m['speed']:.2g}", (x_of(m), y), xytext=(6, 6),
                        textcoords="offset points", fontsize=6)  # fmt: skip
    for state, (marker, colour) in _MARKERS.items():
        if any(label(m) == state for m in members):
            ax.scatter([], [], marker=marker, color=colour, edgecolors="k", linewidths=0.4,
                       label=state)  # fmt: skip
    if norm is not None:
        sm = plt.cm.ScalarMappable(norm=norm, cmap="viridis")
        fig.colorbar(sm, ax=ax, label="period", pad=0.02)
    ax.set_yticks(range(len(rows)), rows)
    ax.set_ylim(-0.5, len(rows) - 0.5)
    if x_key is not None:
        if min(xs) > 0 and max(xs) / min(xs) > 8:
            ax.set_xscale("log")
            ticks = xs
            if len(xs) > 6:  # the 1-2-5 sequence over the range, not every value
                lo, hi = math.floor(math.log10(min(xs))), math.ceil(math.log10(max(xs)))
                ticks = [m * 10.0**e for e in range(lo, hi + 1) for m in (1, 2, 5)]
                ticks = [x for x in ticks if min(xs) / 1.5 <= x <= max(xs) * 1.5]
            ax.set_xticks(ticks, [_format_value(float(x)) for x in ticks])
            ax.minorticks_off()
        ax.set_xlabel(x_key)
    else:
        ax.set_xticks(range(len(xs)), xs, rotation=30, fontsize=7)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.22), ncol=4)
    ax.set_title("long-time states (jaxfil.classify), speeds as labels", fontsize=9)
    fig.tight_layout()
    diagram = directory / f"state_diagram{suffix}.png"
    fig.savefig(diagram)
    plt.close(fig)

    done = [m for m in members if m.get("status") == "complete"]
    # each row's members in order of the x value, left to right
    in_row = {r: sorted((m for m in members if _row_label(m, row_keys) == r), key=x_of)
              for r in rows}  # fmt: skip
    cols = max(len(v) for v in in_row.values())
    fig, axes = plt.subplots(len(rows), cols, figsize=(2.6 * cols, 2.4 * len(rows)), dpi=110,
                             squeeze=False)  # fmt: skip
    for a in axes.ravel():
        a.set_axis_off()
    for m in done:
        t, pos, _ = read_member(directory, m["name"])
        if t is None:
            continue
        late = pos[int(np.floor((1 - m["window_fraction"]) * (t.size - 1))) :]
        pinned = m["boundary"] != "free"
        ref = late[:, :1] if pinned else late.mean(axis=1, keepdims=True)
        rel = late - ref
        _, _, e1, e2 = best_fit_plane(rel)
        row = _row_label(m, row_keys)
        a = axes[rows.index(row), in_row[row].index(m)]
        a.set_axis_on()
        for j, k in enumerate(np.linspace(0, late.shape[0] - 1, 6).astype(int)):
            a.plot(rel[k] @ e1, rel[k] @ e2, "-", lw=1.2, color=plt.cm.viridis(j / 5))
        a.set_title(f"{m['name']}\n{m['state']}, mode {m['dominant_mode']}", fontsize=7)
        a.set_aspect("equal")
        a.set_xticks([])
        a.set_yticks([])
    fig.tight_layout()
    shapes = directory / f"conformations{suffix}.png"
    fig.savefig(shapes)
    plt.close(fig)
    return [diagram, shapes]
