"""The ROS user's parameters: shipped parameter files, generated ones, ``--help``.

- every file of ``config/`` is a ROS 2 parameter file that rcl parses and that its nodes take
  under a namespace (``/**/<node>:``), with only declared parameters at their declared defaults
  (the defaults live in the nodes' ParameterSpec tables; the files are checked against them);
- ``dmp-handover params`` writes the demo's calibration, one file per node, that the nodes take;
- every node executable's ``--help`` lists its parameters and exits 0 without starting anything.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from dmp_handover.nodes import EXECUTABLES
from dmp_handover.nodes._runtime import parameter_specs

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "config"
BAG = REPO / "bags" / "handover_03"
#: Overrides that keep a node from side effects while it is checked (no bag written, no replay).
QUIET = {"robot_recorder": lambda tmp: {"output": str(tmp / "robot")},
         "bag_replay": lambda tmp: {"autoplay": False}}  # fmt: skip


def _module(executable: str):
    import importlib

    return importlib.import_module(EXECUTABLES[executable])


def _flatten(values: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in values.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def _sections(path: Path) -> dict[str, dict]:
    """Node name -> flat parameters of a parameter file (keys must be ``/**/<node>``)."""
    data = yaml.safe_load(path.read_text())
    out = {}
    for key, section in data.items():
        assert key.startswith("/**/"), f"{path.name}: key {key!r} is not /**/<node> (ignored "
        "under a namespace)"
        out[key.removeprefix("/**/")] = _flatten(section["ros__parameters"])
    return out


def _node_with_params_file(executable: str, path: Path, tmp_path: Path, context):
    """The node created by rcl from ``--params-file path`` under namespace /sim."""
    from rclpy.parameter import Parameter

    from dmp_handover.orchestration import node_class

    extra = QUIET.get(executable, lambda _t: {})(tmp_path)
    return node_class(EXECUTABLES[executable])(
        context=context, namespace="sim",
        cli_args=["--ros-args", "--params-file", str(path)],
        parameter_overrides=[Parameter(k, value=v) for k, v in extra.items()],
    )  # fmt: skip


@pytest.fixture
def context():
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx, args=["--ros-args", "--log-level", "error"])
    yield ctx
    rclpy.shutdown(context=ctx)


def test_config_holds_only_parameter_files_at_the_declared_defaults():
    files = sorted(CONFIG.iterdir())
    assert files and all(f.suffix == ".yaml" for f in files)
    for path in files:
        for node, values in _sections(path).items():
            specs = {s.name: s.default for s in parameter_specs(_module(node))}
            for name, value in values.items():
                assert name in specs, f"{path.name}: {node} declares no parameter {name}"
                expected = specs[name]
                numeric = isinstance(expected, float) or (
                    isinstance(expected, list) and all(isinstance(v, float) for v in expected))
                if numeric:
                    np.testing.assert_allclose(value, expected, rtol=1e-12,
                                               err_msg=f"{path.name}: {node}.{name}")  # fmt: skip
                else:
                    assert value == expected, f"{path.name}: {node}.{name} is not the default"


def test_every_config_file_is_accepted_by_rcl_and_applies_under_a_namespace(context, tmp_path):
    for path in sorted(CONFIG.glob("*.yaml")):
        for node_name, values in _sections(path).items():
            node = _node_with_params_file(node_name, path, tmp_path, context)
            quiet = QUIET.get(node_name, lambda _t: {})(tmp_path)
            try:
                assert node.get_fully_qualified_name() == f"/sim/{node_name}"
                for name, value in values.items():
                    if name in quiet:
                        continue
                    got = node.get_parameter(name).value
                    np.testing.assert_equal(list(got) if isinstance(value, list) else got, value)
            finally:
                node.destroy_node()


def test_generated_parameter_files_carry_the_demos_calibration(context, tmp_path):
    from dmp_handover.calibration import write_parameter_files
    from dmp_handover.orchestration import demo_setup

    paths = write_parameter_files(BAG, tmp_path / "params")
    assert [p.stem for p in paths][-1] == "bag_replay"  # started last
    setup = demo_setup(BAG)
    nodes = {}
    try:
        for path in paths:
            (name, values), = _sections(path).items()
            nodes[name] = _node_with_params_file(name, path, tmp_path, context)
            assert values["use_sim_time"] is False  # the system clock, as in a lab
        camera = nodes["skeleton_adapter"].get_parameter("camera_position").value
        np.testing.assert_allclose(camera, setup.camera_in_base.translation, atol=1e-12)
        # the recordings' camera is far from the shipped default [0, 0, 0.4]
        assert np.linalg.norm(np.asarray(camera) - [0.0, 0.0, 0.4]) > 0.5
        posture = nodes["lwr_driver"].get_parameter("initial_posture").value
        np.testing.assert_allclose(posture, setup.initial_posture, atol=1e-12)
        assert nodes["dmp_node"].get_parameter("auto_start").value is True
        replay = nodes["bag_replay"]
        assert Path(replay.get_parameter("bag").value) == BAG.resolve()
        assert set(replay.get_parameter("wait_for_nodes").value) == {
            "skeleton_adapter", "dmp_node", "lwr_driver", "robot_recorder"}
        assert replay.get_parameter("deterministic").value is False
        # no /clock: the recording's headers on the system clock, the graph's inputs only
        assert replay.get_parameter("publish_clock").value is False
        assert replay.get_parameter("restamp").value is True
        assert set(replay.get_parameter("topics").value) == {"/body_tracking_data",
                                                            "/experiment/info"}
        assert nodes["lwr_driver"].get_parameter("state_period").value == pytest.approx(0.01)
    finally:
        for node in nodes.values():
            node.destroy_node()


def test_params_command_writes_one_file_per_node(tmp_path):
    from dmp_handover.cli import main

    assert main(["params", str(BAG), "--out", str(tmp_path / "p")]) == 0
    assert {p.stem for p in (tmp_path / "p").glob("*.yaml")} == {
        "bag_replay", "skeleton_adapter", "dmp_node", "lwr_driver", "robot_recorder"}
    assert main(["params", str(tmp_path / "missing"), "--out", str(tmp_path / "q")]) == 2


@pytest.mark.slow
def test_every_executable_help_lists_its_parameters_and_starts_nothing(tmp_path):
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    processes = {}
    for executable in EXECUTABLES:
        cwd = tmp_path / executable
        cwd.mkdir()
        processes[executable] = (cwd, subprocess.Popen(
            [str(Path(sys.prefix) / "bin" / executable), "--help"], cwd=cwd, env=env,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        ))  # fmt: skip
    for executable, (cwd, process) in processes.items():
        out, err = process.communicate(timeout=120)
        assert process.returncode == 0, f"{executable} --help: status {process.returncode}\n{err}"
        assert out.startswith(f"usage: {executable}")
        for spec in parameter_specs(_module(executable)):
            assert f"  {spec.name} (" in out, f"{executable} --help does not list {spec.name}"
        assert not list(cwd.iterdir()), f"{executable} --help created {list(cwd.iterdir())}"
