#!/usr/bin/env python3
"""Print the table of ``dmp-handover demo --realtime`` against the deterministic demo.

Usage: ``python tools/bench_realtime.py [BAG ...] [--start receiver_onset|auto|both]
[--clock system|recording|both] [--preview on|off|both|LIST] [--json FILE]`` (default: every
bundled recording, both start modes, the real-time graph on the system clock with dmp_node's
preview; about 20 s per recording, start mode, clock and preview). See
:mod:`dmp_handover.benchmarks.realtime` for what is compared; the table
says the machine's load: the real-time runs are on the wall clock.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("MPLBACKEND", "Agg")


def main() -> int:
    from dmp_handover.benchmarks.realtime import (
        CLOCKS,
        PREVIEWS,
        START_MODES,
        format_cycle_table,
        format_table,
        run_comparison,
    )

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("bags", nargs="*", type=Path, help="recordings (default: all bundled)")
    parser.add_argument("--start", choices=[*START_MODES, "both"], default="both")
    parser.add_argument("--clock", choices=[*CLOCKS, "both"], default="system",
                        help="the clock of the real-time graph (demo.realtime_clock)")
    parser.add_argument("--preview", default="on",
                        help="dmp_node's preview: on (its defaults), off (preview_s 0), both, or "
                             "a comma-separated list of those and preview_step_s values (s)")
    parser.add_argument("--json", type=Path, help="also write the rows as JSON")
    parser.add_argument("--workdir", type=Path,
                        help="keep each run's output (logs, bags) here (default: a temporary one)")
    args = parser.parse_args()
    starts = START_MODES if args.start == "both" else (args.start,)
    clocks = CLOCKS if args.clock == "both" else (args.clock,)
    previews = PREVIEWS if args.preview == "both" else tuple(args.preview.split(","))
    report = run_comparison(args.bags or None, starts, workdir=args.workdir, clocks=clocks,
                            previews=previews)
    print(format_table(report))
    print()
    print(format_cycle_table(report))
    if args.json:
        args.json.write_text(json.dumps(report, indent=2, default=str))
    return 0 if all(r["agrees"] for r in report["rows"]) else 1


if __name__ == "__main__":
    raise SystemExit(main())
