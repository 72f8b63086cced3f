#!/usr/bin/env python3
"""Adversarial stress of the running dmp_handover graph: the command line of
:mod:`dmp_handover.testing.stress` (``make stress``).

    python tools/stress.py                       # 60 s of wall time, seed 0
    python tools/stress.py --seconds 10 --seed 3
    python tools/stress.py --steps 5000          # a fixed number of 2 ms steps (reproducible)

Exit status 0 when no violation, no crash and no invalid parameter accepted; 1 otherwise.
"""

import sys

from dmp_handover.testing.stress import main

if __name__ == "__main__":
    sys.exit(main())
