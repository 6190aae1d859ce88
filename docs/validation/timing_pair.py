"""Time two source trees of ssph against each other: ``ssph bench`` and full S-SPH runs, interleaved.

Each figure is measured in a fresh process per run, the trees taking turns
(old, new, old, new, …) so that a drift of the machine's speed hits both
alike; the median of the rounds is printed for each tree with the ratio
new / old.  The S-SPH figures are the solve times the runs report
(``Solution.timings["solve_s"]``) and their total times; ``ssph bench`` gives
the product kernels' ms per call.

Usage (from the repository root; OLD is a checkout of the earlier commit)::

    python docs/validation/timing_pair.py OLD_TREE NEW_TREE [--rounds 3] [--scenes a,b] [--no-bench]

e.g. ``git worktree add /tmp/old HEAD~5`` and then
``python docs/validation/timing_pair.py /tmp/old .``.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys

RUN = ("import json, ssph_core; sol = ssph_core.solve({scene!r}); "
       "print('TIMINGS ' + json.dumps(sol.timings))")
SCENES = ("burgers2d-fourier-ic", "burgers2d-random-viscosity")


def in_tree(tree: str, code: str) -> str:
    """Run ``python -c code`` with ``tree`` first on the import path; its standard output."""
    env = dict(os.environ, PYTHONPATH=os.path.abspath(tree), SSPH_DISABLE_PLUGINS="heat")
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    return done.stdout


def solve_times(tree: str, scene: str) -> dict:
    """``{solve_s, total_s}`` of one S-SPH run of ``scene`` in a fresh process."""
    line = next(x for x in in_tree(tree, RUN.format(scene=scene)).splitlines() if x.startswith("TIMINGS "))
    t = json.loads(line[len("TIMINGS "):])
    return {"solve_s": t["solve_s"], "total_s": t["total_s"]}


def bench_times(tree: str) -> dict:
    """ms per call of each kernel line that ``ssph bench`` prints, keyed by case and kernel."""
    out = in_tree(tree, "import sys; from ssph_core.cli import main; sys.exit(main([\"bench\"]))")
    figures, case = {}, ""
    for line in out.splitlines():
        if line.startswith("triple product,"):
            case = line.split(":")[0][len("triple product, "):]
        m = re.match(r"\s+(.+?) kernel\s+([\d.]+) ms/call", line)
        if m:
            figures[f"{case} / {m.group(1)}"] = float(m.group(2))
    return figures


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old")
    ap.add_argument("new")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--scenes", default=",".join(SCENES))
    ap.add_argument("--no-bench", action="store_true")
    args = ap.parse_args(argv)
    trees = {"old": args.old, "new": args.new}
    samples: dict[str, dict[str, list]] = {}
    jobs = [] if args.no_bench else [("bench", None)]
    jobs += [("solve", s) for s in args.scenes.split(",") if s]
    for r in range(args.rounds):
        for kind, scene in jobs:
            for label, tree in trees.items():
                figures = bench_times(tree) if kind == "bench" else \
                    {f"{scene} {k}": v for k, v in solve_times(tree, scene).items()}
                for key, value in figures.items():
                    samples.setdefault(key, {"old": [], "new": []})[label].append(value)
                print(f"round {r + 1}, {label}: " + ", ".join(f"{k} = {v:.4g}" for k, v in figures.items()),
                      flush=True)
    print(f"\nmedians of {args.rounds} interleaved rounds (s, or ms/call for the bench kernels):")
    print("| figure | old | new | new / old |\n|---|---|---|---|")
    for key, runs in samples.items():
        old, new = statistics.median(runs["old"]), statistics.median(runs["new"])
        print(f"| {key} | {old:.4g} | {new:.4g} | {new / old:.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
