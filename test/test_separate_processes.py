"""The README's one-process-per-node commands on a bundled recording (slow).

``tools/replay_processes.py`` writes the parameter files (``dmp-handover params``) and starts
``skeleton_adapter``, ``dmp_node``, ``lwr_driver``, ``robot_recorder`` and ``bag_replay`` as
processes; ``bag_replay`` must end by itself after the bag, the others on SIGINT, all with
status 0. The recording's calibration must reach the nodes: the driver's first joint state is
the demo's initial posture, and ``human/hand`` (the Kinect skeleton through the recording's
camera pose) follows the giver's motion-capture hand in ``lwr_base`` within the Kinect model's
error (raw hand RMS about 2 cm, config/skeleton_adapter.yaml): a median of 5 cm is far below
what the shipped default camera pose gives (1-1.5 m off). The final error against the
deterministic demo is not asserted: dmp_node runs on the wall clock here (see the README).
"""

from __future__ import annotations

import numpy as np
import pytest
from ros_helpers import REPO, load_tool

pytestmark = [pytest.mark.ros, pytest.mark.slow]

replay = load_tool("replay_processes")


def test_the_readme_commands_replay_a_recording_with_its_calibration(tmp_path):
    from dmp_handover.experiment.evaluate import load_trial
    from dmp_handover.orchestration import demo_setup

    bag = REPO / "bags" / "handover_03"
    result = replay.run_separate(bag, tmp_path)
    assert result["replay_status"] == 0, "bag_replay did not end by itself with status 0"
    assert set(result["exit_codes"].values()) == {0}, result["exit_codes"]
    setup = demo_setup(bag)
    assert result["posture_error_rad"] == pytest.approx(0.0, abs=1e-12)
    run = result["run"]
    assert run.t_hand.size > 30, "human/hand was hardly published"
    trial = load_trial(bag)
    giver = np.column_stack([np.interp(run.t_hand, trial.t_giver, trial.giver[:, i])
                             for i in range(3)])  # fmt: skip
    distance = np.linalg.norm(run.hand - giver, axis=1)
    assert np.median(distance) < 0.05, f"human/hand {np.median(distance):.3f} m off the giver"
    assert setup.camera_from == "recording"
