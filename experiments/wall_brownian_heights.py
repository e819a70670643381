"""Brownian dynamics at the wall samples the Boltzmann distribution of the heights.

    python experiments/wall_brownian_heights.py [--trajectories 1024] [--t-final 30]

A passive tethered trimer next to the no-slip wall (bead 1 pinned at height z1 = 3a, bonds of
rest length 2.5a, spring constant 2, no bending or self-avoidance to speak of, the default WCA
wall), k_BT = 1, run by `jaxfil.simulate` with the Ito drift kT div D of the wall's
configuration-dependent mobility from M exact Boltzmann samples (the rejection sampler of
`tests/test_wall_model.py`) for several relaxation times of the bond orientations (~5-8 time
units at the wall). The histograms of the heights of beads 2 and 3 along the runs are compared
with the exact Boltzmann marginals, computed here by quadrature of

    p(z2, z3) ~ w(z2) w(z3) Phi(z2 - z1) Phi(z3 - z2),
    w(z) = exp(-U_wall(z) / kT),  Phi(d) = int_{|d|}^inf l exp(-k (l - b0)^2 / (2 kT)) dl

(a bond of isotropic direction and length density ~ l^2 exp(-k (l - b0)^2 / 2kT) moves its end
by d along z with density ~ Phi(d)). The same runs without the Ito drift (the velocity plus
the correlated noise only) are shown too: they drift away from it, towards the wall, where the
mobility is smallest. (Started straight and parallel to the wall instead, the runs need far
longer than t = 30 to forget the start: the upright orientations fill in slowly.)

Errors: each trajectory is one independent sample of its time-averaged histogram, so every
bin's standard error is the spread over trajectories / sqrt(M). Prints each bin and the
chi-square of both runs; writes experiments/output/wall_brownian_heights.{json,png}.
"""

import argparse
import json
import pathlib
import sys
import time

import jax
import numpy as np

import jaxfil

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests"))
from test_wall_model import _tethered_trimer_gibbs_samples  # noqa: E402

KT, B0, K, Z1 = 1.0, 2.5, 2.0, 3.0
OUT = pathlib.Path(__file__).parent / "output"


def model():
    return jaxfil.ActiveFilament(
        n_beads=3,
        boundary="tethered",
        fluid="wall",
        stresslet=0.0,
        bond_length=B0,
        spring_constant=K,
        bending_rigidity=1e-8,  # > 0 is required; its Boltzmann weight is 1 to 2e-8
        self_avoidance_strength=0.0,
    )


def boltzmann_marginals(edges, a=1.0, strength=1.0, range_=1.0):
    """Exact bin probabilities of z2 and z3 (quadrature on a fine grid)."""
    z = np.linspace(a + 0.5, Z1 + 2 * (B0 + 8 * np.sqrt(KT / K)), 6001)
    dz = z[1] - z[0]
    g = z - a
    u = np.where(
        g < 2 ** (1 / 6) * range_,
        4 * strength * ((range_ / g) ** 12 - (range_ / g) ** 6) + strength,
        0.0,
    )
    w = np.exp(-u / KT)
    ell = np.linspace(0.0, B0 + 12 * np.sqrt(KT / K), 20001)
    dens = ell * np.exp(-K * (ell - B0) ** 2 / (2 * KT))
    tail = np.concatenate([[0.0], np.cumsum(0.5 * (dens[1:] + dens[:-1]) * np.diff(ell))])
    tail = tail[-1] - tail  # int_ell^inf

    def phi(d):
        return np.interp(np.abs(d), ell, tail, right=0.0)

    p2 = w * phi(z - Z1)  # bead 2 given bead 1
    joint = p2[:, None] * w[None, :] * phi(z[None, :] - z[:, None])  # (z2, z3)
    joint /= joint.sum() * dz * dz
    m2, m3 = joint.sum(1) * dz, joint.sum(0) * dz
    cdf = lambda m: np.concatenate([[0.0], np.cumsum(0.5 * (m[1:] + m[:-1]) * dz)])  # noqa: E731
    return [np.diff(np.interp(edges, z, cdf(m))) for m in (m2, m3)]


def run(fil, positions0, keys, t_final, dt, n_saves, ito):
    """`(M, n_saves, 3, 3)` positions of M runs from `positions0` `(M, 3, 3)`."""
    velocity = fil.velocity_unchecked
    if ito:
        drift = lambda r: velocity(r) + fil.ito_drift(r, KT)  # noqa: E731
    else:
        drift = velocity

    def one(key, r0):
        return jaxfil.brownian_dynamics(
            drift,
            fil.noise_factor,
            r0,
            t_final,
            temperature=KT,
            key=key,
            dt=dt,
            n_saves=n_saves,
        ).positions

    return np.asarray(jax.jit(jax.vmap(one))(keys, positions0))


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trajectories", type=int, default=1024)
    p.add_argument("--t-final", type=float, default=20.0)
    p.add_argument("--burn-in", type=float, default=5.0, help="frames before it are left out")
    p.add_argument("--dt", type=float, default=0.004)
    args = p.parse_args()
    fil = model()
    r0 = _tethered_trimer_gibbs_samples(fil, Z1, KT, args.trajectories, seed=11)
    n_saves = int(round(args.t_final)) + 1
    keys = jax.random.split(jax.random.key(7), args.trajectories)
    edges = np.array([1.9, 2.0, 2.1, 2.2, 2.35, 2.5, 2.75, 3.0, 3.5, 4.0, 5.0, 6.0, 7.0, 12.0])
    exact = boltzmann_marginals(edges)
    first = int(np.searchsorted(np.linspace(0, args.t_final, n_saves), args.burn_in))
    result = {"edges": edges.tolist(), "exact": [e.tolist() for e in exact], "args": vars(args)}
    for ito in (True, False):
        start = time.perf_counter()
        pos = run(fil, r0, keys, args.t_final, args.dt, n_saves, ito)
        took = time.perf_counter() - start
        if ito:  # simulate(temperature=...) is this same chain
            ref = jaxfil.simulate(
                fil, r0[0], 1.0, temperature=KT, key=keys[0], dt=args.dt, n_saves=2
            ).positions[-1]
            check = run(fil, r0[:1], keys[:1], 1.0, args.dt, 2, True)[0, -1]
            assert np.allclose(ref, check, rtol=0, atol=1e-12), "simulate differs"
        z = pos[:, first:, 1:, 2]  # (M, frames, 2)
        name = "with Ito drift" if ito else "without Ito drift"
        rows = []
        for bead in range(2):
            frac = np.stack(
                [np.histogram(zi, bins=edges)[0] / zi.size for zi in z[:, :, bead]]
            )  # per trajectory
            inside = ((z[:, :, bead] >= edges[0]) & (z[:, :, bead] < edges[-1])).mean()
            est, se = frac.mean(0), frac.std(0, ddof=1) / np.sqrt(len(frac))
            zscore = (est - exact[bead]) / np.maximum(se, 1e-300)
            rows.append(
                {
                    "estimate": est.tolist(),
                    "stderr": se.tolist(),
                    "z": zscore.tolist(),
                    "chi2": float(np.sum(zscore**2)),
                    "in_range": float(inside),
                }
            )
            print(
                f"{name}, bead {bead + 2}: chi2 = {np.sum(zscore**2):.1f} over "
                f"{len(est)} bins; min height {z[:, :, bead].min():.3f}"
            )
            for lo, hi, e, s, x in zip(edges[:-1], edges[1:], est, se, exact[bead], strict=True):
                print(
                    f"   [{lo:5.2f}, {hi:5.2f}): {e:.5f} +- {s:.5f}  exact {x:.5f}  "
                    f"({(e - x) / max(s, 1e-300):+.1f} se)"
                )
        result["with_ito" if ito else "without_ito"] = {"beads": rows, "seconds": took}
        print(
            f"{name}: {took:.0f} s for {args.trajectories} x {args.t_final / args.dt:.0f} steps",
            flush=True,
        )
    OUT.mkdir(exist_ok=True)
    (OUT / "wall_brownian_heights.json").write_text(json.dumps(result, indent=1))
    plot(result)


def plot(result):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    edges = np.asarray(result["edges"])
    width = np.diff(edges)
    mid = 0.5 * (edges[1:] + edges[:-1])
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), sharey=True)
    for bead, ax in enumerate(axes):
        ax.stairs(
            np.asarray(result["exact"][bead]) / width,
            edges,
            color="k",
            label="Boltzmann (quadrature)",
        )
        for key, colour, label in (
            ("with_ito", "C0", "simulate (Ito drift)"),
            ("without_ito", "C3", "no Ito drift"),
        ):
            row = result[key]["beads"][bead]
            ax.errorbar(
                mid,
                np.asarray(row["estimate"]) / width,
                yerr=2 * np.asarray(row["stderr"]) / width,
                fmt="o",
                ms=3,
                color=colour,
                label=f"{label}, chi2 {row['chi2']:.0f}",
            )
        ax.set_xscale("log")
        ax.set_xlabel(f"height of bead {bead + 2}, $z/a$")
        ax.set_title(f"bead {bead + 2}")
    axes[0].set_ylabel("probability density")
    axes[0].legend(fontsize=7)
    fig.suptitle(
        "Passive tethered trimer at the wall from Boltzmann samples, $k_BT = 1$, bead 1 at $z = 3a$"
    )
    fig.tight_layout()
    fig.savefig(OUT / "wall_brownian_heights.png", dpi=130)


if __name__ == "__main__":
    main()
