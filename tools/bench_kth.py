"""Cost of the experiment on real people against the number of handovers (scale).

Runs ``evaluate --design within-pair`` (every variant, in memory from the processed CSV files,
no sweep, no figures) on the first 50, 200 and all the files of a folder and prints a table:
wall time, CPU time, per handover, peak memory. Usage::

    python tools/bench_kth.py DATA/processed [50 200 566]

Timing is printed, never asserted (the machine is shared).
"""

from __future__ import annotations

import resource
import sys
import tempfile
import time
from pathlib import Path


def main(argv: list[str]) -> int:
    from dmp_handover.experiment.pairs import run_pair_evaluation

    folder = Path(argv[0])
    files = sorted(folder.glob("*.csv"))
    counts = [int(a) for a in argv[1:]] or [50, 200, len(files)]
    lines = ["| handovers | wall (s) | CPU (s) | CPU per handover (ms) | peak RSS (MiB) |",
             "|---|---|---|---|---|"]
    for n in counts:
        chosen = files[:n]
        wall, cpu = time.perf_counter(), time.process_time()
        with tempfile.TemporaryDirectory() as out:
            run_pair_evaluation(chosen, Path(out), designs=("within pair",), progress=True)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        lines.append(f"| {len(chosen)} | {wall:.1f} | {cpu:.1f} | {1e3 * cpu / len(chosen):.1f} "
                     f"| {rss:.0f} |")
        print(lines[-1], file=sys.stderr)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
