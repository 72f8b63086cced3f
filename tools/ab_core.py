#!/usr/bin/env python3
"""A/B of the DMP core's speed: a git revision against the working tree, interleaved.

    python tools/ab_core.py dc01954              # 3 rounds each
    python tools/ab_core.py HEAD~3 --rounds 5

The revision is checked out into a temporary git worktree; each round runs the same timing
script once in a fresh process per side (old, then new), so both see the same background load.
Timed: one online ``step`` (the ``dmp_step_us`` input of ``dmp-handover bench``: 3-D decoupled
DMP, kv = D, moving goal, dt = 1 ms, step table made), a 1000-step ``rollout`` with a moving
goal, and ``DMP.learn`` on the 1000-sample demonstration; BLAS on one thread, as in the bench.
Printed: median and minimum of each, per round, and the ratio of the medians over all rounds.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]

TIMING = r"""
import json, sys, timeit
import numpy as np
sys.path.insert(0, sys.argv[1])
from threadpoolctl import threadpool_limits
threadpool_limits(1)
from dmp_handover.benchmarks import core
data = core.inputs()
dmp = core.learn_ours(data)
batch = core._ours_step_batch(dmp, data, 2000)
step = np.concatenate([batch(i) for i in range(20)]) / 1e3
t = np.arange(1000) * 0.001
goal = data.goals[:1000]
rollout = np.array(timeit.repeat(lambda: dmp.rollout(t, goal=goal), number=1, repeat=100)) * 1e3
learn = np.array(timeit.repeat(lambda: core.learn_ours(data), number=1, repeat=100)) * 1e3
print(json.dumps({name: [float(np.median(v)), float(v.min())] for name, v in
                  (("step_us", step), ("rollout_ms", rollout), ("learn_ms", learn))}))
"""


def _run(tree: Path) -> dict[str, list[float]]:
    done = subprocess.run([sys.executable, "-c", TIMING, str(tree)], capture_output=True,
                          text=True, check=True)  # fmt: skip
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("revision", help="git revision to compare the working tree with")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds (default 3)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="dmp_ab_") as tmp:
        old = Path(tmp) / "old"
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", "-f", str(old),
                        args.revision], check=True, capture_output=True)  # fmt: skip
        try:
            results: dict[str, list[dict]] = {"old": [], "new": []}
            for k in range(args.rounds):
                for side, tree in (("old", old), ("new", REPO)):
                    results[side].append(_run(tree))
                    row = "  ".join(f"{n} {v[0]:.3f} (min {v[1]:.3f})"
                                    for n, v in results[side][-1].items())  # fmt: skip
                    print(f"round {k + 1} {side:3s}  {row}", flush=True)
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(old)],
                           check=False, capture_output=True)  # fmt: skip
    print(f"median of the medians, {args.revision} -> working tree:")
    for name in results["new"][0]:
        before = float(np.median([r[name][0] for r in results["old"]]))
        after = float(np.median([r[name][0] for r in results["new"]]))
        print(f"  {name:11s} {before:8.3f} -> {after:8.3f}  ({before / after:.2f}x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
