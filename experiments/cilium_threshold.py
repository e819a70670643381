"""The cilium: threshold of a clamped N = 32 filament standing on a no-slip wall, against the
same filament in the unbounded fluid (paper parameters, A_c = 52.4 unbounded).

    python experiments/cilium_threshold.py [--n-beads 32] [--height 3]

Prints both thresholds, the kind of bifurcation (Hopf: a complex pair crossing) and the
frequency at onset, and the wall's shift of the threshold.
"""

import argparse
import math
import time

import jaxfil
from jaxfil._stability import WALL_REST_HEIGHT  # noqa: F401  (documented default height)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n-beads", type=int, default=32)
    p.add_argument("--range", type=float, nargs=2, default=(0.0, 200.0))
    p.add_argument("--n-scan", type=int, default=21)
    args = p.parse_args()
    rows = []
    for fluid in ("unbounded", "wall"):
        fil = jaxfil.ActiveFilament(n_beads=args.n_beads, boundary="clamped", fluid=fluid)
        start = time.perf_counter()
        th = jaxfil.stability_threshold(fil, tuple(args.range), n_scan=args.n_scan)
        took = time.perf_counter() - start
        lam = th.eigenvalue
        rows.append((fluid, th))
        print(
            f"{fluid:9s}: A_c = {th.activity_number:.6g} (s0_c = {th.stresslet:.6g}), "
            f"{th.kind}, eigenvalue {lam.real:.2e} {lam.imag:+.4e}i, "
            f"period at onset {2 * math.pi / abs(lam.imag) if lam.imag else math.inf:.4g}"
            f"  ({took:.1f} s)",
            flush=True,
        )
    (_, un), (_, wa) = rows
    print(f"wall / unbounded threshold: {wa.activity_number / un.activity_number:.4f}")


if __name__ == "__main__":
    main()
