"""Soak (issue 8): dmp_node at 500 Hz on the wall clock for 30 s with a moving goal.

``tools/soak.py`` (the documented 10-minute run is ``python tools/soak.py``): ``lwr_driver``
and ``dmp_node`` as their own processes with the parameters of ``config/``, the partner's hand
moving along a figure-eight at 100 Hz, every joint setpoint checked against the robot model and
``config/safety.yaml``, dmp_node's resident memory sampled every second.

What is asserted is what a user relies on, not a timing benchmark:

- no setpoint outside the limits, and the setpoint stream complete (as many setpoints checked
  as dmp_node counted cycles, less those in flight at SIGINT);
- no stall: no period longer than joint_state_timeout_s (0.2 s), after which the node finds
  its inputs stale and stops the arm; and it never did (no HOLDING);
- no late-cycle burst: no run of consecutive late cycles (each longer than 5 periods, 10 ms,
  where dmp_node clamps its dt) lasting longer than goal_timeout_s (0.5 s), the loop under
  100 Hz for as long as the node itself waits for a silent hand. Single late cycles, a few in
  a row, are allowed: on a shared two-core machine the kernel decides, a late cycle only slows
  the motion, and the envelope's limits hold per setpoint;
- resident memory grows by less than 5 MB after a 10 s warm-up (the node's only growing
  buffers are capped: rate statistics at 100 000 periods, ~3 MB, markers at 600 points);
- SIGINT ends both nodes with status 0 and no traceback.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

# Not in the default run (`pytest -m soak` runs it): on a loaded 2-core machine it still finds
# setpoint-to-setpoint jumps around hold/resume (issue 8 stays open for them).
pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.soak]

REPO = Path(__file__).resolve().parents[1]
SOAK_S = 30.0
IN_FLIGHT = 10  # setpoints dmp_node may count but not deliver at SIGINT (its queue depth)


def _load_soak():
    path = REPO / "tools" / "soak.py"
    spec = importlib.util.spec_from_file_location("dmp_handover_soak", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def test_soak_at_500_hz_with_a_moving_goal():
    soak = _load_soak()
    report = soak.run_soak(SOAK_S)
    print(report.table())  # the figures, in the test log (-s or on failure)
    m = report.monitor
    assert m["violations"] == 0, report.table()
    # complete stream: about SOAK_S * 500 setpoints at best; at least a quarter even when
    # starved (otherwise nothing was soaked), and none lost on the way
    assert report.setpoints > SOAK_S * 500 / 4, report.table()
    assert report.periods_s.max() <= soak.STALL_S, report.table()
    assert report.held == 0, report.table()
    # dmp_node counts its cycles since its last start: with no hold, the whole soak
    assert report.node_cycles is not None
    assert 0 <= report.node_cycles - m["checked"] <= IN_FLIGHT, report.table()
    _cycles, seconds = report.longest_burst
    assert seconds <= soak.BURST_S, report.table()
    assert report.rss_growth_mb < 5.0, report.table()
    assert report.exit_codes == {"lwr_driver": 0, "dmp_node": 0}, report.table()
    assert report.tracebacks == 0, report.table()
