"""Summarise a `JAXFIL_TEST_PROFILE=DIR pytest` run: where the suite's time goes.

Usage: python tests/profile_summary.py DIR [--top 30]

Prints the totals over all tests (wall, tracing, lowering, XLA compilation, number of XLA
compilations and of persistent-cache hits), then the slowest tests with their split, then per
file, then the programs that took longest to compile summed over the run.
"""

import argparse
import collections
import glob
import json
import os


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("directory")
    parser.add_argument("--top", type=int, default=30)
    args = parser.parse_args()
    records = []
    for path in glob.glob(os.path.join(args.directory, "*.jsonl")):
        with open(path) as fh:
            records += [json.loads(line) for line in fh if line.strip()]
    keys = ("wall_s", "trace_s", "lower_s", "xla_s", "n_xla", "cache_hits")
    total = {k: sum(r.get(k, 0.0) for r in records) for k in keys}
    print(f"{len(records)} tests: " + "  ".join(f"{k} {total[k]:.0f}" for k in keys))
    header = f"{'wall':>7} {'trace':>6} {'lower':>6} {'xla':>6} {'n_xla':>5} {'hits':>4}  test"

    def row(r, name):
        return (
            f"{r.get('wall_s', 0):7.1f} {r.get('trace_s', 0):6.1f} {r.get('lower_s', 0):6.1f} "
            f"{r.get('xla_s', 0):6.1f} {r.get('n_xla', 0):5.0f} "
            f"{r.get('cache_hits', 0):4.0f}  {name}"
        )

    print("\nslowest tests\n" + header)
    for r in sorted(records, key=lambda r: -r["wall_s"])[: args.top]:
        print(row(r, r["test"]))
    files = collections.defaultdict(lambda: collections.defaultdict(float))
    for r in records:
        for k in keys:
            files[r["test"].split("::")[0]][k] += r.get(k, 0.0)
    print("\nper file\n" + header)
    for name, r in sorted(files.items(), key=lambda kv: -kv[1]["wall_s"]):
        print(row(r, name))
    programs = collections.defaultdict(lambda: [0.0, 0])
    for r in records:
        for name, secs in r.get("programs", []):
            programs[name][0] += secs
            programs[name][1] += 1
    print("\nprograms by XLA time (top 5 of each test, summed)")
    for name, (secs, n) in sorted(programs.items(), key=lambda kv: -kv[1][0])[: args.top]:
        print(f"{secs:7.1f} s  {n:3d} tests  {name}")


if __name__ == "__main__":
    main()
