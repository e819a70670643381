"""Run files on disk: H5MD 1.1 (HDF5 for molecular data), with jaxfil's own names kept as links.

A `jaxfil run` file is an H5MD 1.1 file (https://nongnu.org/h5md/h5md.html) that analysis
programs reading H5MD (MDAnalysis's `H5MDReader`, VMD's H5MD plugin, pyh5md) open directly:

    /h5md                          version = [1, 1]
        author                     name
        creator                    name = "jaxfil", version
        (modules/units)            version = [1, 0], system = "SI"   (only when units are set)
    /particles/filament            (filaments for a suspension: all M N beads, filament-major)
        box                        dimension = 3, boundary = ["none", "none", "none"]
        position
            value   (T, N, 3)      bead positions; (unit) when `output.length_unit` is set
            time    (T,)           save times; (unit) when `output.time_unit` is set
            step    (T,)           the save index 0, 1, ..., T - 1 (adaptive solver steps do not
                                   fall on the save times; `num_steps` counts them)
    /connectivity/bonds (B, 2)     bonded bead pairs, particles_group -> /particles/filament(s)
    /t                             hard link to /particles/filament/position/time
    /positions                     hard link to .../position/value: (T, N, 3); for a suspension
                                   a virtual dataset (T, M, N, 3) over the flat (T, M N, 3) value

and the root attributes `config` (the resolved configuration, TOML), `jaxfil_version`, `status`,
`num_steps`, `wall_time_s` and, once classified, `state`, `state_summary`, `classification`.
Quantities are in the configuration's own units unless `output.length_unit` and
`output.time_unit` name physical ones (H5MD unit strings such as "um" and "s"): there is no
`unit` attribute then, as H5MD prescribes for data without a declared unit (MDAnalysis reads such
files with `convert_units=False`).

String attributes are variable-length strings, as MDAnalysis writes and reads them (its reader
compares `unit` with `str` keys). Files written by jaxfil before H5MD (real `/t` and
`/positions` datasets only) are still read, appended to and resumed.
"""

import getpass
from typing import NamedTuple

import h5py
import numpy as np

__all__ = ["RunFile", "read_run"]

H5MD_VERSION = (1, 1)


class RunFile(NamedTuple):
    """A `jaxfil run` file, read whole (`read_run`).

    - `t`: save times `(T,)`.
    - `positions`: `(T, N, 3)`, or `(T, M, N, 3)` for a suspension of M filaments.
    - `config`: the resolved configuration (a dict as in the TOML file).
    - `attrs`: the file's root attributes (`status`, `num_steps`, `state`, ...).
    """

    t: np.ndarray
    positions: np.ndarray
    config: dict
    attrs: dict


def _author():
    try:
        return getpass.getuser()
    except Exception:  # no user name in this environment (some containers)
        return "unknown"


def _group_name(n_filaments):
    return "filament" if n_filaments is None else "filaments"


def bonds(n_beads, n_filaments=None):
    """Bonded pairs `(B, 2)` of particle indices, filament-major."""
    m = 1 if n_filaments is None else n_filaments
    i = np.arange(n_beads - 1)
    pairs = [np.stack([k * n_beads + i, k * n_beads + i + 1], axis=1) for k in range(m)]
    return np.concatenate(pairs).astype(np.int32)


def create(path, r0, attrs, *, length_unit=None, time_unit=None):
    """A new run file holding the first frame `r0` at t = 0: `(N, 3)`, or `(M, N, 3)`."""
    r0 = np.asarray(r0, np.float64)
    n_filaments = r0.shape[0] if r0.ndim == 3 else None
    n_beads = r0.shape[-2]
    flat = r0.reshape(-1, 3)
    with h5py.File(path, "w") as f:
        h5md = f.create_group("h5md")
        h5md.attrs["version"] = np.asarray(H5MD_VERSION, np.int32)
        h5md.create_group("author").attrs["name"] = _author()
        creator = h5md.create_group("creator")
        creator.attrs["name"] = "jaxfil"
        creator.attrs["version"] = str(attrs["jaxfil_version"])
        if length_unit is not None or time_unit is not None:
            units = h5md.create_group("modules/units")
            units.attrs["version"] = np.asarray((1, 0), np.int32)
            units.attrs["system"] = "SI"
        particles = f.create_group(f"particles/{_group_name(n_filaments)}")
        box = particles.create_group("box")
        box.attrs["dimension"] = np.int32(3)
        box.attrs["boundary"] = ["none"] * 3
        position = particles.create_group("position")
        value = position.create_dataset(
            "value", data=flat[None], maxshape=(None, *flat.shape), chunks=(1, *flat.shape)
        )
        time = position.create_dataset("time", data=np.zeros(1), maxshape=(None,), chunks=True)
        position.create_dataset("step", data=np.zeros(1, np.int64), maxshape=(None,), chunks=True)
        if length_unit is not None:
            value.attrs["unit"] = length_unit
        if time_unit is not None:
            time.attrs["unit"] = time_unit
        connectivity = f.create_group("connectivity")
        bond = connectivity.create_dataset("bonds", data=bonds(n_beads, n_filaments))
        bond.attrs["particles_group"] = particles.ref
        f["t"] = time  # hard links: the same datasets under jaxfil's own names
        if n_filaments is None:
            f["positions"] = value
        else:
            _suspension_view(f, value, n_filaments, n_beads)
        for key, val in attrs.items():
            f.attrs[key] = val


def _suspension_view(f, value, n_filaments, n_beads):
    """`/positions` as a virtual `(T, M, N, 3)` dataset over the flat H5MD value `(T, M N, 3)`."""
    n_frames = value.shape[0]
    layout = h5py.VirtualLayout(shape=(n_frames, n_filaments, n_beads, 3), dtype=value.dtype)
    source = h5py.VirtualSource(".", value.name, shape=value.shape)  # "." : this same file
    for k in range(n_filaments):
        layout[:, k] = source[:, k * n_beads : (k + 1) * n_beads]
    if "positions" in f:
        del f["positions"]
    f.create_virtual_dataset("positions", layout)


def append(path, t, positions, steps, wall):
    """Append frames `t` `(K,)`, `positions` `(K, N, 3)` or `(K, M, N, 3)`; add the chunk's solver
    steps and wall time to `num_steps` and `wall_time_s`.

    The file is open only while a finished chunk is appended: a run killed while computing
    leaves a consistent file holding every chunk completed so far. The times are written
    last: their length is what `resume` counts as done, so a kill in the middle of an append
    leaves the frames before it (longer position arrays are cut back by the next append)."""
    positions = np.asarray(positions, np.float64)
    with h5py.File(path, "a") as f:
        old = f["t"].shape[0]
        new = old + len(t)
        if "particles" in f:
            position = f[f"particles/{next(iter(f['particles']))}/position"]
            value = position["value"]
            value.resize((new, *value.shape[1:]))
            value[old:] = positions.reshape(len(t), -1, 3)
            position["step"].resize((new,))
            position["step"][old:] = np.arange(old, new)
            if positions.ndim == 4:
                _suspension_view(f, value, positions.shape[1], positions.shape[2])
        else:  # a file written before the H5MD layout
            f["positions"].resize((new, *f["positions"].shape[1:]))
            f["positions"][old:] = positions
        f["t"].resize((new,))
        f["t"][old:] = t
        f.attrs["num_steps"] = int(f.attrs["num_steps"]) + steps
        f.attrs["wall_time_s"] = float(f.attrs["wall_time_s"]) + wall


def read_run(path) -> RunFile:
    """Read a `jaxfil run` output file whole.

    **Arguments:** `path` of an HDF5 file written by `jaxfil run` / `jaxfil.run` (the H5MD layout,
    or the layout of files written before it).

    **Returns:** a `RunFile` `(t, positions, config, attrs)`.

    **Raises:** `ValueError` if the file is missing or not a jaxfil run file.
    """
    import tomllib

    from ._io import resolve_config

    try:
        with h5py.File(path, "r") as f:
            t = f["t"][...]
            positions = f["positions"][: t.size]  # times are written last (`append`)
            attrs = dict(f.attrs)
            text = attrs["config"]
    except (OSError, KeyError) as e:
        raise ValueError(f"{str(path)!r} is not a readable jaxfil run file: {e}") from None
    return RunFile(t, positions, resolve_config(tomllib.loads(text)), attrs)
