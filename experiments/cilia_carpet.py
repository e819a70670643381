"""A carpet of cilia: M clamped filaments standing on the wall, coupled through its flow.

    python experiments/cilia_carpet.py [--shape 4 4] [--n-beads 16] [--spacing 30]
        [--lattice square] [--activity 250] [--t-final 3e6] [--chunk 1.5e5] [--rtol 1e-6]
        [--atol 1e-6] [--analyse] [--window T0 T1]

Every cilium is a clamped `ActiveFilament(fluid="wall")` standing upright from height 3a on
the sites of the lattice (`jaxfil.lattice_carpet`), each kicked independently along x; the
carpet is a `jaxfil.Suspension` (the M pin forces solved jointly, all beads coupled by the
wall's kernels), integrated by `jaxfil.Rodas5P` with the carpet's exact structured Jacobian
(`Suspension.velocity_jacobian`). One N = 16 cilium alone at A_s = 250 beats with period
1.53e5 (its threshold: A_c = 231.6 at the wall, 141.8 in the unbounded fluid); what pairs and
carpets of them do is in the README's wall section. The run goes in chunks of `--chunk` time units,
each saved at once under `experiments/output/carpet_<tag>/`: a killed run resumes from its
last chunk.

Analysis (`--analyse`, or at the end): each cilium's tip displacement along x from its base,
its phase from the analytic signal (Hilbert transform of the late window), the Kuramoto order
parameter |<exp(i phi)>| against time, the mean phase lag between neighbours along x and
along y (a metachronal wave: a steady lag; synchrony: zero), a kymograph of the tip
displacement along the first row, and a picture of the last frame. Writes
`experiments/output/carpet_<tag>.{json,png}`.
"""

import argparse
import json
import pathlib
import time

import jax.numpy as jnp
import numpy as np

import jaxfil

OUT = pathlib.Path(__file__).resolve().parent / "output"


def setup(args):
    nx, ny = args.shape
    fil = jaxfil.ActiveFilament.from_activity_number(
        args.activity, n_beads=args.n_beads, boundary="clamped", fluid="wall"
    )
    sus = jaxfil.Suspension(fil, nx * ny)
    r0 = jaxfil.lattice_carpet(
        (nx, ny), args.n_beads, args.spacing, lattice=args.lattice, perturbation=0.05, seed=1
    )
    tag = f"{args.lattice}{nx}x{ny}_N{args.n_beads}_d{args.spacing:g}_A{args.activity:g}"
    return sus, r0, tag


def chunks(folder):
    return sorted(folder.glob("chunk_*.npz"))


def run(args):
    sus, r0, tag = setup(args)
    folder = OUT / f"carpet_{tag}"
    folder.mkdir(parents=True, exist_ok=True)
    done = chunks(folder)
    t0, r = 0.0, r0
    if done:
        last = np.load(done[-1])
        t0, r = float(last["t"][-1]), jnp.asarray(last["positions"][-1])
        print(f"resuming from {done[-1].name} at t = {t0:g}", flush=True)
    k = len(done)
    while t0 < args.t_final * (1 - 1e-12):
        span = min(args.chunk, args.t_final - t0)
        start = time.perf_counter()
        traj = jaxfil.simulate_suspension(
            sus,
            r,
            span,
            t0=t0,
            n_saves=args.saves_per_chunk + 1,
            rtol=args.rtol,
            atol=args.atol,
            solver=jaxfil.Rodas5P(),
            max_steps=200_000,
        )
        t, pos = np.asarray(traj.t), np.asarray(traj.positions)
        np.savez_compressed(folder / f"chunk_{k:04d}.npz", t=t, positions=pos)
        print(
            f"chunk {k}: t = {t[0]:g} to {t[-1]:g}, {int(traj.stats['num_steps'])} steps, "
            f"{time.perf_counter() - start:.0f} s",
            flush=True,
        )
        t0, r, k = float(t[-1]), jnp.asarray(pos[-1]), k + 1
    return folder, tag


def analyse(folder, tag, args):
    parts = [np.load(p) for p in chunks(folder)]
    t = np.concatenate([parts[0]["t"]] + [p["t"][1:] for p in parts[1:]])
    pos = np.concatenate([parts[0]["positions"]] + [p["positions"][1:] for p in parts[1:]])
    nx, ny = args.shape
    tip = pos[:, :, -1, 0] - pos[:, :, 0, 0]  # (T, M) tip displacement along x
    # the window of the phase statistics: the second half by default, or `--window t0 t1`
    # (e.g. a synchronised stretch before the cilia collapse)
    if args.window is None:
        late = t >= t[-1] * 0.5
    else:
        late = (t >= args.window[0]) & (t <= args.window[1])
    sig = tip - tip[late].mean(0)
    spec = np.fft.fft(sig, axis=0)
    h = np.zeros(len(t))
    h[0] = 1.0
    h[1 : (len(t) + 1) // 2] = 2.0
    if len(t) % 2 == 0:
        h[len(t) // 2] = 1.0
    phase = np.angle(np.fft.ifft(spec * h[:, None], axis=0))  # (T, M)
    order = np.abs(np.mean(np.exp(1j * phase), axis=1))
    grid = phase.reshape(len(t), ny, nx)

    def lag(d):
        return float(np.angle(np.mean(np.exp(1j * d)[late]))) if d.size else None

    lag_x = lag(grid[:, :, 1:] - grid[:, :, :-1])
    lag_y = lag(grid[:, 1:, :] - grid[:, :-1, :])
    amp = float(np.sqrt(2) * sig[late].std())
    up = np.where((sig[late][:-1, 0] < 0) & (sig[late][1:, 0] >= 0))[0]
    periods = np.diff(t[late][up])
    # collective tilt: each tip's horizontal displacement from its base, resolved towards the
    # carpet's centre (positive: leaning inwards), and the closest approach of two cilia
    base = pos[-1, :, 0, :2]
    tip_h = pos[-1, :, -1, :2] - base
    centre = base - base.mean(0)
    dist = np.linalg.norm(centre, axis=1)
    inward = -np.sum(tip_h * centre, axis=1) / np.where(dist > 0, dist, 1.0)
    last = pos[-1]
    gaps = np.linalg.norm(last[:, None, :, None] - last[None, :, None, :], axis=-1)
    gaps[np.arange(len(last)), np.arange(len(last))] = np.inf
    length = np.linalg.norm(np.diff(last, axis=1), axis=-1).sum(1)
    result = {
        "tag": tag,
        "t_final": float(t[-1]),
        "frames": len(t),
        "window": [float(t[late][0]), float(t[late][-1])],
        "tip_amplitude": amp,
        "mean_lean_x_in_window": [round(float(v), 3) for v in tip[late].mean(0)],
        "periods_in_window": int(periods.size),
        "period_in_window": float(periods.mean()) if periods.size else None,
        "order_parameter_late": float(order[late].mean()),
        "order_parameter_first_tenth": float(order[: max(1, len(t) // 10)].mean()),
        "phase_lag_x": lag_x,
        "phase_lag_y": lag_y,
        "min_height": float(pos[..., 2].min()),
        "inward_lean_last": [round(float(v), 3) for v in inward],
        "closest_beads_of_two_cilia_last": float(gaps.min()),
        "contour_length_last": [round(float(v), 3) for v in length],
    }
    print(json.dumps(result, indent=1))
    (OUT / f"carpet_{tag}.json").write_text(json.dumps(result, indent=1))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    ax = axes[0]
    row = tip[:, :nx]
    ax.imshow(
        row.T, aspect="auto", origin="lower", cmap="RdBu_r", extent=(t[0], t[-1], 0.5, nx + 0.5)
    )
    ax.set_xlabel("t")
    ax.set_ylabel("cilium along x (first row)")
    ax.set_title("kymograph: tip displacement along x")
    ax = axes[1]
    ax.plot(t, order)
    ax.set_ylim(0, 1.05)
    ax.set_xlabel("t")
    ax.set_ylabel("order parameter |<exp(i phi)>|")
    ax.set_title(f"neighbour phase lags (rad): x {lag_x}, y {lag_y}")
    ax = axes[2]
    for r in pos[-1]:
        ax.plot(r[:, 0], r[:, 2], "-", lw=1)
    ax.axhline(0.0, color="k", lw=2)
    ax.set_aspect("equal")
    ax.set_xlabel("x / a")
    ax.set_ylabel("z / a")
    ax.set_title(f"t = {t[-1]:.3g}")
    fig.suptitle(f"carpet {tag}")
    fig.tight_layout()
    fig.savefig(OUT / f"carpet_{tag}.png", dpi=110)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--shape", type=int, nargs=2, default=(4, 4))
    p.add_argument("--n-beads", type=int, default=16)
    p.add_argument("--spacing", type=float, default=30.0)
    p.add_argument("--lattice", default="square", choices=("square", "hexagonal"))
    p.add_argument("--activity", type=float, default=250.0)
    p.add_argument("--t-final", type=float, default=3e6)
    p.add_argument("--chunk", type=float, default=1.5e5)
    p.add_argument("--rtol", type=float, default=1e-6)
    p.add_argument("--atol", type=float, default=1e-6)
    p.add_argument("--saves-per-chunk", type=int, default=50)
    p.add_argument("--analyse", action="store_true", help="analyse the saved chunks only")
    p.add_argument(
        "--window", type=float, nargs=2, default=None, help="time window of the phase statistics"
    )
    args = p.parse_args()
    if args.analyse:
        _, _, tag = setup(args)
        analyse(OUT / f"carpet_{tag}", tag, args)
        return
    folder, tag = run(args)
    analyse(folder, tag, args)


if __name__ == "__main__":
    main()
