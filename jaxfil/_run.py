"""The main job: run a configured simulation in chunks, writing each to HDF5 as it completes."""

import pathlib
import time

import h5py
import jax
import numpy as np

from ._h5md import append, create
from ._integrate import simulate
from ._io import build, chunk_edges, config_to_toml, resolve_config
from ._rosenbrock import Rodas5P
from ._suspension import Suspension, simulate_suspension

__all__ = ["run", "resume"]

_SOLVERS = {
    "kvaerno5": "Kvaerno5",
    "kvaerno3": "Kvaerno3",
    "tsit5": "Tsit5",
    "dopri8": "Dopri8",
    "euler": "Euler",
}


def _version():
    from . import __version__

    return __version__


def _solver(run_cfg):
    import diffrax

    if run_cfg["solver"] == "rodas5p":
        return Rodas5P()
    cls = getattr(diffrax, _SOLVERS[run_cfg["solver"]])
    if "root_find_kappa" not in run_cfg and "root_find_max_steps" not in run_cfg:
        return cls()
    # diffrax's defaults: VeryChord with kappa 1e-2, 10 iterations
    root_finder = diffrax.with_stepsize_controller_tols(diffrax.VeryChord)(
        kappa=run_cfg.get("root_find_kappa", 1e-2)
    )
    return cls(root_finder=root_finder, root_find_max_steps=run_cfg.get("root_find_max_steps", 10))


def _create(path, config, r0):
    path.parent.mkdir(parents=True, exist_ok=True)
    attrs = {
        "config": config_to_toml(config),
        "jaxfil_version": _version(),
        "status": "running",
        "num_steps": 0,
        "wall_time_s": 0.0,
    }
    out = config["output"]
    create(path, r0, attrs, length_unit=out.get("length_unit"), time_unit=out.get("time_unit"))


def _integrate(path, config, fil, start_chunk, r_start, *, progress, log):
    run_cfg = config["run"]
    n_saves, chunks = run_cfg["n_saves"], run_cfg["chunks"]
    edges = chunk_edges(n_saves, chunks)
    times = np.linspace(0.0, run_cfg["t_final"], n_saves)
    temperature = config["fluid"]["temperature"]
    base_key = jax.random.key(run_cfg["seed"])
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(
            total=float(run_cfg["t_final"]),
            initial=float(times[edges[start_chunk]]),
            unit="t",
            desc="jaxfil run",
            bar_format="{l_bar}{bar}| t = {n:.4g}/{total:.4g} [{elapsed}<{remaining}]",
        )
    r = r_start
    try:
        for c in range(start_chunk, chunks):
            i0, i1 = edges[c], edges[c + 1]
            start = time.perf_counter()
            kwargs = {}
            if temperature > 0:
                kwargs = {"temperature": temperature, "key": jax.random.fold_in(base_key, c)}
                for name in ("dt", "noise", "lanczos_iterations"):
                    if name in run_cfg:
                        kwargs[name] = run_cfg[name]
            solve = simulate_suspension if isinstance(fil, Suspension) else simulate
            traj = solve(
                fil,
                r,
                float(times[i1] - times[i0]),
                t0=float(times[i0]),
                n_saves=i1 - i0 + 1,
                rtol=run_cfg["rtol"],
                atol=run_cfg["atol"],
                solver=_solver(run_cfg),
                **kwargs,
            )
            positions = np.asarray(traj.positions)
            wall = time.perf_counter() - start
            append(path, times[i0 + 1 : i1 + 1], positions[1:], traj.stats["num_steps"], wall)
            r = traj.positions[-1]
            if log is not None:
                log(f"chunk {c + 1}/{chunks} written: t = {times[i1]:.6g}")
            if bar is not None:
                bar.update(float(times[i1] - times[i0]))
    finally:
        if bar is not None:
            bar.close()
    with h5py.File(path, "a") as f:
        f.attrs["status"] = "complete"
    _record_state(path, fil, log)


def _record_state(path, fil, log):
    """Classify the finished run and store the result and key observables as attributes."""
    import json

    with h5py.File(path, "r") as f:
        t = f["t"][...]
        positions = f["positions"][: t.size]  # times are written last (`append`)
    if isinstance(fil, Suspension):
        state = {"state": "unclassified", "reason": "suspension (not classified)"}
        summary = "unclassified (suspensions are not classified)"
    elif t.size < 16:
        state = {"state": "unclassified", "reason": "fewer than 16 saved frames"}
        summary = "unclassified (fewer than 16 saved frames)"
    else:
        from ._classify import classify
        from ._observables import bead_velocities, dissipated_power

        v = bead_velocities(fil, positions)
        c = classify(t, positions, v, boundary=fil.boundary)
        state, summary = c.as_dict(), c.summary()
        # the mean power over the classified window
        start = int(np.searchsorted(t, c.window[0]))
        power = dissipated_power(fil, positions[start:], v[start:])
        state["mean_power"] = float(np.mean(power.total))
        state["mean_power_forces"] = float(np.mean(power.forces))
        state["active_power"] = float(np.mean(power.active))
    with h5py.File(path, "a") as f:
        f.attrs["state"] = state["state"]
        f.attrs["state_summary"] = summary
        f.attrs["classification"] = json.dumps(state)
    if log is not None:
        log(f"long-time state: {summary}")


def run(config=None, path=None, *, progress=False, log=None):
    """Run a configuration (a dict as in the TOML file; defaults fill the rest).

    Integrates in `run.chunks` chunks; after each, its frames are appended to the HDF5 file at
    `path` (default `output.path`), so an interrupted run keeps every completed chunk and can be
    continued with `resume`. The file is H5MD 1.1 (bead positions in
    `/particles/filament/position/{value,time,step}`; layout in `jaxfil._h5md`), read by
    MDAnalysis and other H5MD tools, and by `jaxfil.read_run`; `jaxfil export` writes extended
    XYZ and VTK. jaxfil's own names stay: `/t` `(T,)` and `/positions` `(T, N, 3)`
    (`(T, M, N, 3)` for a `[suspension]` of M filaments) are links to the same data. Root
    attributes:
    `config` (the fully resolved configuration as TOML), `jaxfil_version`, `status`
    (`"running"` or `"complete"`), `num_steps`, `wall_time_s`, and once complete `state` (the
    `jaxfil.classify` label of the long-time state), `state_summary` (one line) and
    `classification` (JSON: the label and the observables behind it: mean |V_CM| and
    |Omega|, period, deformation ratio, beat amplitude, planarity, window; and the mean
    `jaxfil.dissipated_power` over the window, `mean_power`, with its force part
    `mean_power_forces` (-dU/dt, near zero in a steady state) and `active_power`).

    **Returns:** `(path, config)`.

    **Raises:** `ValueError` for a bad configuration; `SolveError` if a chunk fails (the file
    then holds every chunk before it).
    """
    config = resolve_config(config)  # idempotent: a resolved configuration passes unchanged
    path = pathlib.Path(path or config["output"]["path"])
    fil, r0 = build(config)
    _create(path, config, r0)
    _integrate(path, config, fil, 0, r0, progress=progress, log=log)
    return path, config


def resume(path, *, progress=False, log=None):
    """Continue the run stored in `path` from its last complete chunk.

    **Returns:** `(path, config)`. A run already complete is left untouched.

    **Raises:** `ValueError` if the file is not a jaxfil run or is inconsistent.
    """
    import tomllib

    path = pathlib.Path(path)
    try:
        with h5py.File(path, "r") as f:
            text = f.attrs["config"]
            status = f.attrs["status"]
            n_done = f["t"].shape[0]
            r_last = f["positions"][n_done - 1]
    except (OSError, KeyError) as e:
        raise ValueError(f"{str(path)!r} is not a readable jaxfil run file: {e}") from None
    config = resolve_config(tomllib.loads(text))
    if status == "complete":
        if log is not None:
            with h5py.File(path, "r") as f:
                summary = f.attrs.get("state_summary", "not classified")
            log(f"run already complete; nothing to do. long-time state: {summary}")
        return path, config
    edges = chunk_edges(config["run"]["n_saves"], config["run"]["chunks"])
    if n_done - 1 not in edges:
        raise ValueError(f"{str(path)!r} holds {n_done} frames, not a whole number of chunks.")
    fil, _ = build(config, positions=False)
    start = edges.index(n_done - 1)
    if log is not None:
        log(f"resuming at chunk {start + 1}/{config['run']['chunks']} ({n_done} frames on disk)")
    _integrate(path, config, fil, start, jax.numpy.asarray(r_last), progress=progress, log=log)
    return path, config
