"""The ROS user's path: ``colcon build`` lays the package out for ``ros2 run``.

Builds the source tree with colcon (from PyPI, in the venv) into a temporary directory, checks the
install layout (every executable in ``lib/dmp_handover``, ``package.xml`` and the ament resource
marker in ``share``), then starts every installed node executable the way ``ros2 run`` would
(``install/setup.bash`` sourced), waits until each node is visible on the ROS graph, interrupts
each process group with SIGINT and expects a clean exit: status 0 and no traceback.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)
PACKAGE = "dmp_handover"
#: Node executables (console scripts of setup.py), the node name each one creates and a topic
#: it publishes or subscribes once its constructor is done (docs/ros_graph.md): the sign
#: that it is up and running, not still starting.
NODE_EXECUTABLES = {
    "skeleton_adapter": ("skeleton_adapter", "/human/hand"),
    "dmp_node": ("dmp_node", "/lwr/joint_trajectory"),
    "lwr_driver": ("lwr_driver", "/joint_states"),
    "bag_replay": ("bag_replay", "/clock"),
    "robot_recorder": ("robot_recorder", "/joint_states"),
}
EXECUTABLES = (*NODE_EXECUTABLES, "robot_description", "joint_trajectory_controller_mock",
               "forward_command_controller_mock", "dmp-handover")  # fmt: skip
#: Arguments that keep an executable running until SIGINT (bag_replay ends after its bag).
RUN_ARGS = {"bag_replay": ("--ros-args", "-p", "exit_when_done:=false")}
#: Generous bounds for 2 shared cores (these are time-outs, never asserted speeds).
BUILD_TIMEOUT_S = 120.0
STARTUP_TIMEOUT_S = 45.0
STOP_TIMEOUT_S = 15.0

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(shutil.which("colcon", path=str(VENV / "bin")) is None,
                       reason="colcon not installed in this environment"),
]  # fmt: skip


@pytest.fixture(scope="module")
def install(tmp_path_factory) -> Path:
    """``colcon build --symlink-install`` of the repository into a temporary directory."""
    base = tmp_path_factory.mktemp("colcon")
    command = [
        str(VENV / "bin" / "colcon"), "--log-base", str(base / "log"), "build",
        "--symlink-install", "--base-paths", str(REPO),
        "--build-base", str(base / "build"), "--install-base", str(base / "install"),
    ]  # fmt: skip
    env = {**os.environ, "PATH": f"{VENV / 'bin'}{os.pathsep}{os.environ.get('PATH', '')}"}
    result = subprocess.run(
        command, cwd=base, env=env, capture_output=True, text=True, timeout=BUILD_TIMEOUT_S
    )
    assert result.returncode == 0, f"colcon build failed:\n{result.stdout}\n{result.stderr}"
    return base / "install"


def test_layout_holds_every_executable_and_the_package_index(install):
    lib = install / PACKAGE / "lib" / PACKAGE
    for name in EXECUTABLES:
        exe = lib / name
        assert exe.is_file(), f"{exe} missing after colcon build"
        assert os.access(exe, os.X_OK), f"{exe} is not executable"
    share = install / PACKAGE / "share"
    assert (share / PACKAGE / "package.xml").is_file()
    assert (share / "ament_index" / "resource_index" / "packages" / PACKAGE).is_file()
    assert (install / "setup.bash").is_file()
    # The node configuration ships with the package (resources.config_dir of a colcon install).
    assert (share / PACKAGE / "config" / "dmp_node.yaml").is_file()
    # config/ holds ROS parameter files only; the graph configuration is package data
    assert not (share / PACKAGE / "config" / "graph.yaml").exists()
    assert (share / PACKAGE / "urdf" / "lwr4plus.urdf").is_file()


def _sourced_command(install: Path, executable: str, *args: str) -> list[str]:
    """Run ``executable`` with ``install/setup.bash`` sourced, as a ROS user's shell would."""
    script = f'source "{install}/setup.bash" && exec "{executable}" "$@"'
    return ["bash", "-c", script, executable, *args]


def _environment() -> dict[str, str]:
    env = dict(os.environ)
    env["AMENT_PREFIX_PATH"] = str(VENV)  # setup.bash prepends the install prefix
    env["PATH"] = f"{VENV / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    env["PYTHONUNBUFFERED"] = "1"
    env.pop("PYTHONPATH", None)
    return env


def test_command_line_runs_from_the_install(install, tmp_path):
    exe = install / PACKAGE / "lib" / PACKAGE / "dmp-handover"
    result = subprocess.run(
        _sourced_command(install, str(exe), "--help"), cwd=tmp_path, env=_environment(),
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "demo" in result.stdout


def _ready_nodes(observer) -> set[str]:
    """Nodes on the graph that already have their characteristic topic."""
    ready = set()
    for name, namespace in observer.get_node_names_and_namespaces():
        topics = {t for t, _ in observer.get_publisher_names_and_types_by_node(name, namespace)}
        topics |= {t for t, _ in observer.get_subscriber_names_and_types_by_node(name, namespace)}
        ready |= {n for n, topic in NODE_EXECUTABLES.values() if n == name and topic in topics}
    return ready


def test_each_node_executable_starts_and_stops_cleanly(install, tmp_path):
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    lib = install / PACKAGE / "lib" / PACKAGE
    env = _environment()
    processes: dict[str, subprocess.Popen] = {}
    context = Context()
    rclpy.init(context=context)
    observer = Node("colcon_layout_observer", context=context)
    try:
        for exe in NODE_EXECUTABLES:
            workdir = tmp_path / exe
            workdir.mkdir()
            processes[exe] = subprocess.Popen(
                _sourced_command(install, str(lib / exe), *RUN_ARGS.get(exe, ())), cwd=workdir,
                env=env,
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                start_new_session=True,  # its own process group, so SIGINT reaches only it
            )  # fmt: skip
        deadline = time.monotonic() + STARTUP_TIMEOUT_S
        expected = {name for name, _topic in NODE_EXECUTABLES.values()}
        seen: set[str] = set()
        while time.monotonic() < deadline and not expected <= seen:
            seen |= _ready_nodes(observer)
            exited = {e: p.returncode for e, p in processes.items() if p.poll() is not None}
            if exited:
                break
            time.sleep(0.2)
        early = {e: p for e, p in processes.items() if p.poll() is not None}
        for exe, process in early.items():
            _out, err = process.communicate()
            pytest.fail(f"{exe} exited on its own with status {process.returncode}:\n{err}")
        assert expected <= seen, f"nodes never appeared on the graph: {sorted(expected - seen)}"
        time.sleep(1.0)  # let every node run its loops a little
        for process in processes.values():
            os.killpg(process.pid, signal.SIGINT)
        for exe, process in processes.items():
            _out, err = process.communicate(timeout=STOP_TIMEOUT_S)
            # Clean: exit status 0 (run_node catches the interrupt) and no traceback.
            assert process.returncode == 0, f"{exe} exited with {process.returncode}:\n{err}"
            assert "Traceback" not in err, f"{exe} printed a traceback on SIGINT:\n{err}"
    finally:
        for process in processes.values():
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGINT)
                try:
                    process.wait(timeout=STOP_TIMEOUT_S)
                except subprocess.TimeoutExpired:
                    os.killpg(process.pid, signal.SIGKILL)
                    process.wait()
        observer.destroy_node()
        rclpy.shutdown(context=context)
