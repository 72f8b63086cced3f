"""Helpers the in-process ROS tests share (the ``ros`` fixture itself is in conftest.py)."""

import sys
import time
from pathlib import Path

HANG_GUARD_S = 20.0  # only to fail instead of hanging; never a timing assertion


def spin_until(executor, predicate, guard=HANG_GUARD_S):
    """Spin ``executor`` until ``predicate()`` holds; fail after ``guard`` seconds."""
    deadline = time.monotonic() + guard
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError("condition not reached (hang guard)")
        executor.spin_once(timeout_sec=0.01)


def executable(console_script, module):
    """The installed console script (what users run), else ``python -m module``."""
    script = Path(sys.executable).with_name(console_script)
    return [str(script)] if script.exists() else [sys.executable, "-m", module]
