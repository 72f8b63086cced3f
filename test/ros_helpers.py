"""Helpers the in-process ROS tests share (the ``ros`` fixture itself is in conftest.py)."""

import importlib.util
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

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


def sigint_after_log(command, ready_text, env=None):
    """Start ``command`` in its own process group, wait until it logs ``ready_text``, SIGINT
    the group; return ``(exit status, everything it printed)``."""
    import os
    import signal
    import subprocess

    proc = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        env=env or dict(os.environ, PYTHONUNBUFFERED="1"), start_new_session=True,
    )  # fmt: skip
    lines = []
    try:
        deadline = time.monotonic() + HANG_GUARD_S
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            lines.append(line)
            if ready_text in line or not line:
                break
        assert any(ready_text in line for line in lines), lines
        time.sleep(1.0)  # the log comes from the constructor: let spinning start
        os.killpg(proc.pid, signal.SIGINT)
        output, _ = proc.communicate(timeout=HANG_GUARD_S)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
            proc.wait(timeout=HANG_GUARD_S)
    return proc.returncode, "".join(lines) + output


def replay_setpoints(graph, steps, start_step):
    """The joint setpoints (array, one row a setpoint) of ``steps`` deterministic replay steps
    of an in-process demo ``graph``, ``dmp/start`` called after step ``start_step``."""
    import numpy as np
    from trajectory_msgs.msg import JointTrajectory

    trace = []
    graph.node("lwr_driver").create_subscription(
        JointTrajectory, "lwr/joint_trajectory",
        lambda m: trace.append(list(m.points[0].positions)), 100,
    )  # fmt: skip
    assert graph.wait_for_connections(10.0)
    replay = graph.node("bag_replay")
    for k in range(steps):
        assert replay.step()
        graph.spin_until_idle()
        if k == start_step:
            ok, message = graph.call_trigger("dmp/start")
            assert ok, message
    return np.array(trace)


def load_tool(name):
    """The module of ``tools/<name>.py`` (the tools are scripts, not package modules),
    imported once per test process."""
    module_name = f"dmp_handover_{name}"  # the name tools/soak.py gives stress.py too
    if module_name in sys.modules:
        return sys.modules[module_name]
    spec = importlib.util.spec_from_file_location(module_name, REPO / "tools" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module  # dataclasses look their module up here
    spec.loader.exec_module(module)
    return module
