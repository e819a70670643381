"""Active axes off the tangent (the paper's general model): thresholds of the straight filament
against the direction cosines, and the states above them.

The active axis of each bead is `p = cos(theta) t + sin(theta) n` (the plane t-n) or
`cos(theta) t + sin(theta) b` (t-b), with `(t, n, b)` the Frenet frame, regularised where the
filament is straight (`jaxfil.active_axes`: the axis turns onto the tangent as the curvature
falls below `axis_curvature_scale` = eps, tilting off it by about sin(theta) k / eps). On the
straight filament every axis is the tangent, so the straight stationary state is the
tangent-only model's, and eps sets the gain with which bending tilts the axes about it: the
thresholds are reported for two values of eps.

Part 1 (`--part thresholds`): the first instability of free and tethered N = 32 filaments over
theta, in both planes, for eps = 1e-3 and 1e-2 (1 / a): the largest transverse growth rate on a
grid of A_s in steps of 2 up to 1500 (`jaxfil.scan`), its first crossing refined by
`jaxfil.stability_threshold`; kind (simple or Hopf) and, for t-b, the share of the critical mode
in the second transverse direction (t-n tilts leave the two transverse directions decoupled).

Part 2 (`--part states`): runs from a slightly perturbed straight shape (3-d random kick) at a
given A_s above threshold, classified (`jaxfil.classify`) over the last half, with the late
shapes' planarity, mean curvature and torsion (averaged over the frames of the last half), the
handedness (sign of the torsion) and the pitch and radius of the helix of that curvature and
torsion.

    python experiments/active_axis_states.py --part thresholds
    python experiments/active_axis_states.py --part states

Outputs in `experiments/output/`: `active_axis_thresholds.{json,txt,png}`,
`active_axis_states.{json,txt,png}`. Results are cached in the JSON files (rerun with `--fresh`).
"""

import argparse
import json
import pathlib
import time

import jax.numpy as jnp
import numpy as np

import jaxfil

OUT = pathlib.Path(__file__).resolve().parent / "output"
N = 32
ANGLES = (0.0, 1.0, 2.0, 5.0, 10.0, 20.0, 45.0, 90.0)  # degrees
SCALES = (1e-3, 1e-2)


def axis(theta_deg, plane):
    th = np.radians(theta_deg)
    return (np.cos(th), np.sin(th), 0.0) if plane == "n" else (np.cos(th), 0.0, np.sin(th))


def filament(boundary, theta, plane, eps, **kw):
    return jaxfil.ActiveFilament(
        N, boundary=boundary, active_axis=axis(theta, plane), axis_curvature_scale=eps, **kw
    )


def thresholds(fresh):
    path = OUT / "active_axis_thresholds.json"
    rows = [] if fresh or not path.exists() else json.loads(path.read_text())
    done = {(r["boundary"], r["plane"], r["theta"], r["eps"]) for r in rows}
    for boundary in ("tethered", "free"):
        for eps in SCALES:
            for plane in ("n", "b"):
                # t-n: the sign of theta matters (tilt towards or away from the centre of
                # curvature); t-b: -theta is the mirror image, the same threshold
                angles = ANGLES if plane == "b" else tuple(-a for a in ANGLES[:0:-1]) + ANGLES
                for theta in angles:
                    if theta == 0.0 and plane == "b":
                        continue  # the same axis as (0, t-n)
                    if theta == -90.0:
                        continue  # p = -n: the same stresslets as p = n
                    if (boundary, plane, theta, eps) in done:
                        continue
                    t0 = time.perf_counter()
                    fil = filament(boundary, theta, plane, eps)
                    th = first_threshold(fil)
                    mode = np.asarray(th.mode)
                    if mode.ndim == 2 and plane == "b":
                        share = np.linalg.norm(mode, axis=0)
                        out_of_plane = float(share.min() / max(share.max(), 1e-300))
                    else:  # t-n: the y and z blocks decouple and are equal (degenerate pair)
                        out_of_plane = 0.0
                    row = {
                        "boundary": boundary,
                        "plane": plane,
                        "theta": theta,
                        "eps": eps,
                        "A_c": th.activity_number,
                        "kind": th.kind,
                        "frequency": abs(complex(th.eigenvalue).imag),
                        "two_plane_share": out_of_plane,
                        "seconds": time.perf_counter() - t0,
                    }
                    rows.append(row)
                    path.write_text(json.dumps(rows, indent=1))
                    print(
                        f"{boundary:9s} eps={eps:g} t-{plane} theta={theta:5.1f}: "
                        f"A_c={th.activity_number:9.3f} {th.kind:6s} "
                        f"omega={row['frequency']:.3e} share={out_of_plane:.2f} "
                        f"({row['seconds']:.0f} s)",
                        flush=True,
                    )
    write_threshold_table(rows)
    plot_thresholds(rows)


GRID = np.linspace(0.0, 1508.0, 755)  # steps of 2, in five pieces of 151: brackets crossings


def first_threshold(fil):
    """The first crossing of the largest transverse growth rate over `GRID` (a vmapped
    `jaxfil.scan`, in pieces of 151 activities), refined by `stability_threshold` inside its
    bracket; a coarse scan can step over a narrow unstable window, this grid does so only
    below its spacing of 2."""
    g = []
    for piece in GRID.reshape(5, 151):
        g.append(np.asarray(jaxfil.scan(fil, piece).eigenvalues[:, 0].real))
    g = np.concatenate(g)
    cross = np.nonzero((g[:-1] < 0) & (g[1:] >= 0))[0]
    if not cross.size:
        return jaxfil.stability_threshold(fil, (GRID[-2], GRID[-1]), n_scan=2)  # none
    i = int(cross[0])
    return jaxfil.stability_threshold(fil, (GRID[i], GRID[i + 1]), n_scan=2)


def write_threshold_table(rows):
    lines = [
        "Thresholds A_c of the straight N = 32 filament, active axis cos(theta) t + sin(theta) "
        "n (t-n) or b (t-b),",
        "regularised below the curvature eps (1/a); 'share': the smaller transverse "
        "direction's share of the critical mode.",
        "",
        f"{'boundary':9s} {'eps':>6s} {'plane':5s} {'theta':>6s} {'A_c':>10s} {'kind':6s} "
        f"{'omega':>10s} {'share':>6s}",
    ]
    for r in sorted(rows, key=lambda r: (r["boundary"], r["eps"], r["plane"], r["theta"])):
        lines.append(
            f"{r['boundary']:9s} {r['eps']:6g} t-{r['plane']:3s} {r['theta']:6.1f} "
            f"{r['A_c']:10.3f} {r['kind']:6s} {r['frequency']:10.3e} {r['two_plane_share']:6.2f}"
        )
    (OUT / "active_axis_thresholds.txt").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def plot_thresholds(rows):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, boundary in zip(axes, ("tethered", "free"), strict=True):
        base = [r for r in rows if r["boundary"] == boundary and r["theta"] == 0.0]
        for eps, ls in zip(SCALES, ("-", "--"), strict=True):
            for plane, colour in (("n", "C0"), ("b", "C3")):
                sel = [
                    r
                    for r in rows
                    if r["boundary"] == boundary
                    and r["eps"] == eps
                    and (r["plane"] == plane or r["theta"] == 0.0)
                ]
                sel = sorted(sel, key=lambda r: r["theta"])
                x = [r["theta"] for r in sel]
                y = [r["A_c"] for r in sel]
                ax.plot(x, y, ls, color=colour, marker="o", ms=3, label=f"t-{plane}, eps={eps:g}")
        if base:
            ax.axhline(base[0]["A_c"], color="k", lw=0.5)
        ax.set_xscale("symlog", linthresh=1.0)
        ax.set_yscale("log")
        ax.set_xlabel("theta (degrees)")
        ax.set_title(f"{boundary}, N = {N}")
    axes[0].set_ylabel("A_c")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(OUT / "active_axis_thresholds.png", dpi=120)


# ----------------------------------------------------------------------------------------------


def torsion_curvature(r):
    """Mean |curvature| and mean signed torsion (1/a) of a shape, from the discrete binormals."""
    b = np.diff(r, axis=0)
    bh = b / np.linalg.norm(b, axis=1, keepdims=True)
    cross = np.cross(bh[:-1], bh[1:])
    sin_phi = np.linalg.norm(cross, axis=1)
    kappa = sin_phi / np.linalg.norm(b[:-1], axis=1)
    bn = cross / np.maximum(sin_phi, 1e-300)[:, None]
    # torsion: the turn of the binormal about the bond between consecutive joints
    s = np.einsum("ij,ij->i", np.cross(bn[:-1], bn[1:]), bh[1:-1])
    c = np.einsum("ij,ij->i", bn[:-1], bn[1:])
    # the angle between the binormal lines, in (-pi/2, pi/2]: a planar curve's binormal flips
    # at an inflection, which is not torsion
    tau = np.arctan2(s * np.sign(c), np.abs(c)) / np.linalg.norm(b[1:-1], axis=1)
    ok = (sin_phi[:-1] > 1e-3) & (sin_phi[1:] > 1e-3)
    return float(np.mean(kappa)), float(np.mean(tau[ok])) if ok.any() else 0.0


STATE_RUNS = (
    # boundary, theta, plane, A_s (the tangent-only thresholds: tethered 27.8, free 70.1)
    ("tethered", 0.0, "n", 200.0),
    ("tethered", 10.0, "n", 200.0),
    ("tethered", 0.01, "b", 200.0),  # the smallest binormal tilts: where the beat leaves
    ("tethered", 0.1, "b", 200.0),  # its plane
    ("tethered", 0.3, "b", 200.0),
    ("tethered", 1.0, "b", 200.0),
    ("tethered", 2.0, "b", 200.0),
    ("tethered", 5.0, "b", 200.0),
    ("tethered", 10.0, "b", 200.0),
    ("tethered", 10.0, "b", 40.0),
    ("free", 0.0, "n", 200.0),
    ("free", 10.0, "b", 200.0),
    ("free", -10.0, "b", 200.0),  # the mirror image (z -> -z start): the opposite handedness
)


def analyse(fil, boundary, theta, plane, a_s, eps, t, r, steps, wall):
    """The measures of one run's saved frames `r` `(T, N, 3)` at times `t`."""
    v = np.asarray(jaxfil.bead_velocities(fil, jnp.asarray(r)))
    cls = jaxfil.classify(t, r, v, boundary=boundary, window=0.5)
    # averaged over the frames of the last half (a beat's torsion changes within a period)
    kappa, tau = np.mean([torsion_curvature(f) for f in r[len(r) // 2 :]], axis=0)
    kappa, tau = float(kappa), float(tau)
    plan = np.asarray(jaxfil.planarity(r[len(r) // 2 :]))
    planar = float(plan.max()) < 1e-3 * float(fil.contour_length)
    return {
        "boundary": boundary,
        "theta": theta,
        "plane": plane,
        "A_s": a_s,
        "eps": eps,
        "state": cls.state,
        "period": float(cls.period),
        "planarity_max": float(plan.max()),
        "mean_curvature": kappa,
        "mean_torsion": tau,
        "handedness": "planar" if planar else ("right" if tau > 0 else "left"),
        "helix_pitch": None if planar else float(2 * np.pi * tau / (kappa**2 + tau**2)),
        "helix_radius": None if planar else float(kappa / (kappa**2 + tau**2)),
        "steps": int(steps),
        "seconds": float(wall),
    }


def states(fresh, t_final, eps):
    path = OUT / "active_axis_states.json"
    rows = []
    shapes = {}
    for boundary, theta, plane, a_s in STATE_RUNS:
        key = (boundary, theta, plane, a_s)
        npz = OUT / f"active_axis_state_{boundary}_{plane}{theta:g}_A{a_s:g}_T{t_final:g}.npz"
        fil = jaxfil.ActiveFilament.from_activity_number(
            a_s,
            n_beads=N,
            boundary=boundary,
            active_axis=axis(theta, plane),
            axis_curvature_scale=eps,
        )
        if npz.exists() and not fresh:
            saved = np.load(npz)
            t, r, steps, wall = saved["t"], saved["positions"], saved["steps"], saved["seconds"]
        else:
            rng = np.random.default_rng(1)
            kick = 0.05 * jnp.asarray(rng.standard_normal((N, 3))).at[0].set(0.0)
            if plane == "b" and theta < 0:  # the mirror image (z -> -z) of the +theta run's
                kick = kick * jnp.array([[1.0, 1.0, -1.0]])
            t0 = time.perf_counter()
            traj = jaxfil.simulate(
                fil, jaxfil.straight(N) + kick, t_final, n_saves=401, max_steps=400_000
            )
            wall = time.perf_counter() - t0
            t, r = np.asarray(traj.t), np.asarray(traj.positions)
            steps = int(traj.stats["num_steps"])
            np.savez_compressed(npz, t=t, positions=r, steps=steps, seconds=wall)
        row = analyse(fil, boundary, theta, plane, a_s, eps, t, r, steps, wall)
        rows.append(row)
        path.write_text(json.dumps(rows, indent=1))
        shapes[key] = r[-1]
        print(json.dumps(row), flush=True)
    lines = [
        f"States of N = {N} filaments from a perturbed straight shape to t = {t_final:g} "
        f"(eps = {eps:g}); classified over the last half.",
        "",
        f"{'boundary':9s} {'axis':8s} {'A_s':>6s} {'state':26s} {'planarity':>9s} "
        f"{'kappa':>8s} {'tau':>9s} {'hand':6s} {'pitch':>8s} {'radius':>7s}",
    ]
    for r in rows:
        pitch = "" if r["helix_pitch"] is None else f"{r['helix_pitch']:8.1f}"
        radius = "" if r["helix_radius"] is None else f"{r['helix_radius']:7.1f}"
        lines.append(
            f"{r['boundary']:9s} t-{r['plane']}{r['theta']:<5g} {r['A_s']:6g} {r['state']:26s} "
            f"{r['planarity_max']:9.2f} {r['mean_curvature']:8.4f} {r['mean_torsion']:9.5f} "
            f"{r['handedness']:6s} {pitch:>8s} {radius:>7s}"
        )
    (OUT / "active_axis_states.txt").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    plot_states(shapes)


def plot_states(shapes):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = list(shapes)
    cols = (len(keys) + 1) // 2
    fig = plt.figure(figsize=(2.8 * cols, 6.6))
    for i, key in enumerate(keys):
        ax = fig.add_subplot(2, cols, i + 1, projection="3d")
        r = shapes[key] - shapes[key].mean(axis=0)
        ax.plot(*r.T, "-o", ms=2)
        lim = np.abs(r).max()
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_zlim(-lim, lim)
        boundary, theta, plane, a_s = key
        ax.set_title(f"{boundary}\nt-{plane} {theta:g} deg, A={a_s:g}", fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_zticks([])
    fig.tight_layout()
    fig.savefig(OUT / "active_axis_states.png", dpi=110)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--part", choices=("thresholds", "states"), required=True)
    parser.add_argument("--fresh", action="store_true", help="ignore cached results")
    parser.add_argument("--t-final", type=float, default=3e6, help="states: run length")
    parser.add_argument("--eps", type=float, default=1e-3, help="states: axis_curvature_scale")
    args = parser.parse_args()
    OUT.mkdir(exist_ok=True)
    if args.part == "thresholds":
        thresholds(args.fresh)
    else:
        states(args.fresh, args.t_final, args.eps)


if __name__ == "__main__":
    main()
