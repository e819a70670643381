"""Trajectories for viewers: extended XYZ (OVITO, ASE, VMD) and legacy VTK polylines (ParaView).

Both are plain text. Every bead is a particle of type `X`, carrying its filament and its index
along the filament; the filament's bonds are polylines (VTK) or the bead order (XYZ). Lengths
and times are in the run's own units (`output.length_unit`, `output.time_unit` when set).
"""

import pathlib

import numpy as np

from ._h5md import read_run

__all__ = ["export_run", "write_xyz", "write_vtk"]

FORMATS = ("xyz", "vtk")


def _frames(positions):
    """`(T, N, 3)` or `(T, M, N, 3)` -> `(T, M, N, 3)`."""
    positions = np.asarray(positions, np.float64)
    return positions[:, None] if positions.ndim == 3 else positions


def _xyz_frame(r, t, k, lines):
    """One extended XYZ frame of `r` `(M, N, 3)` at time `t`, frame index `k`."""
    m, n = r.shape[:2]
    lines.append(f"{m * n}")
    lines.append(
        'Properties=species:S:1:pos:R:3:filament:I:1:bead:I:1 pbc="F F F" '
        f"Time={float(t)!r} frame={int(k)}"
    )
    for f in range(m):
        for b in range(n):
            x, y, z = (repr(float(v)) for v in r[f, b])
            lines.append(f"X {x} {y} {z} {f} {b}")


def write_xyz(path, t, positions, frames=None):
    """Write frames to one extended XYZ file.

    **Arguments:**

    - `path`: output file.
    - `t`: times `(T,)`; `positions`: `(T, N, 3)` or `(T, M, N, 3)` (M filaments).
    - `frames`: indices of the frames to write (default all).

    Each frame: the particle count, then a comment line
    `Properties=species:S:1:pos:R:3:filament:I:1:bead:I:1 pbc="F F F" Time=... frame=...`, then
    one line a bead: `X x y z filament bead` (coordinates at full float64 precision).
    """
    r = _frames(positions)
    frames = range(len(t)) if frames is None else frames
    lines = []
    for k in frames:
        _xyz_frame(r[k], t[k], k, lines)
    pathlib.Path(path).write_text("\n".join(lines) + "\n")


def write_vtk(path, t, positions, frames=None):
    """Write frames to one legacy VTK file (ASCII POLYDATA).

    **Arguments:** as `write_xyz`.

    Every filament of every frame written is one polyline through its beads; point data
    `filament`, `bead`, `frame` (int) and `time` (float) tell them apart. One frame a file (see
    `export_run`) is the usual time series for ParaView; all frames in one file overlay them,
    colourable by `time`.
    """
    r = _frames(positions)
    frames = list(range(len(t)) if frames is None else frames)
    m, n = r.shape[1:3]
    n_lines = len(frames) * m
    points = r[frames].reshape(-1, 3)
    frame_of = np.repeat(np.asarray(frames, int), m * n)
    lines = [
        "# vtk DataFile Version 3.0",
        f"jaxfil filaments: {m} of {n} beads, frames {frames[0]}..{frames[-1]}",
        "ASCII",
        "DATASET POLYDATA",
        f"POINTS {len(points)} double",
    ]
    lines.extend(" ".join(repr(float(v)) for v in p) for p in points)
    lines.append(f"LINES {n_lines} {n_lines * (n + 1)}")
    for line in range(n_lines):
        lines.append(" ".join(str(v) for v in [n, *range(line * n, (line + 1) * n)]))
    lines.append(f"POINT_DATA {len(points)}")
    fields = {
        "filament": np.tile(np.repeat(np.arange(m), n), len(frames)),
        "bead": np.tile(np.arange(n), len(frames) * m),
        "frame": frame_of,
    }
    for name, values in fields.items():
        lines.append(f"SCALARS {name} int 1")
        lines.append("LOOKUP_TABLE default")
        lines.extend(str(int(v)) for v in values)
    lines.append("SCALARS time double 1")
    lines.append("LOOKUP_TABLE default")
    lines.extend(repr(float(t[k])) for k in frame_of)
    pathlib.Path(path).write_text("\n".join(lines) + "\n")


def export_run(path, fmt, output=None, *, per_frame=False, stride=1):
    """Export a `jaxfil run` file for viewers.

    **Arguments:**

    - `path`: the run's HDF5 file.
    - `fmt`: `"xyz"` (extended XYZ) or `"vtk"` (legacy VTK polylines).
    - `output`: output file (default: `path` with the format's suffix); with `per_frame` the
      stem of the files `STEM_00000.EXT`, `STEM_00001.EXT`, ... (the frame index).
    - `per_frame`: one file a frame instead of one file.
    - `stride`: every `stride`-th frame (>= 1), always from frame 0.

    **Returns:** the list of files written.

    **Raises:** `ValueError` for an unknown format, a bad stride or a file that is not a run.
    """
    if fmt not in FORMATS:
        raise ValueError(f"`format` must be one of {list(FORMATS)}; got {fmt!r}.")
    if isinstance(stride, bool) or int(stride) != stride or stride < 1:
        raise ValueError(f"`stride` must be an integer >= 1; got {stride!r}.")
    run = read_run(path)
    path = pathlib.Path(path)
    output = pathlib.Path(output) if output else path.with_suffix(f".{fmt}")
    write = write_xyz if fmt == "xyz" else write_vtk
    frames = list(range(0, len(run.t), int(stride)))
    if not per_frame:
        write(output, run.t, run.positions, frames)
        return [output]
    written = []
    stem = output.with_suffix("")
    for k in frames:
        name = stem.parent / f"{stem.name}_{k:05d}.{fmt}"
        write(name, run.t, run.positions, [k])
        written.append(name)
    return written
