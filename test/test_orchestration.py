"""Building the graph from Python, one process or one process per node, and the demo."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from ros_helpers import replay_setpoints

from dmp_handover.errors import InputError
from dmp_handover.orchestration import (
    NODE_MODULES,
    build_graph,
    load_graph_config,
    node_class,
    node_parameters,
    run_demo,
)

pytestmark = pytest.mark.ros

CONTRACT_FIELDS = {"bag", "formulation", "rmse_m", "final_error_m", "reversal_m",
                   "time_to_goal_s", "peak_speed_mps"}  # fmt: skip


def _bundled_bag():
    from dmp_handover.recordings import bundled_recordings

    return bundled_recordings()[0]


# ---------------------------------------------------------------------------------- config
def test_bundled_config_builds_every_node_of_the_package():
    cfg = load_graph_config()
    assert set(cfg["nodes"]) == set(NODE_MODULES)
    assert cfg["use_sim_time"] is True
    for entry in cfg["nodes"].values():
        assert node_class(entry["module"]).__module__ == entry["module"]
        for path in entry["params_files"]:
            assert path.is_file()


@pytest.mark.parametrize(
    ("nodes", "message"),
    [
        ({"x": {"executable": "no_such_node"}}, "unknown executable"),
        ({"dmp_node": {"executable": "dmp_node", "colour": "red"}}, "unknown keys"),
        ({"dmp_node": {"executable": "dmp_node", "params_file": "missing.yaml"}}, "not found"),
        ({"dmp_node": ["not", "a", "mapping"]}, "must be a mapping"),
        ({}, "non-empty 'nodes'"),
        ({"dmp_node": {"executable": "dmp_node", "nice": "high"}}, "nice must be an integer"),
        ({"dmp_node": {"executable": "dmp_node", "nice": -21}}, "nice must be an integer"),
    ],
)
def test_bad_config_is_refused_naming_the_entry(nodes, message):
    with pytest.raises(InputError, match=message):
        load_graph_config({"nodes": nodes})


def test_process_commands_run_at_the_configured_niceness_when_allowed(tmp_path):
    """graph.yaml's ``nice`` prefixes the node's command with ``nice -n N`` where a process
    may take that priority; the bag's clock source is never on simulated time."""
    from dmp_handover.orchestration.processes import can_renice, process_command

    cfg = load_graph_config()
    assert cfg["nodes"]["dmp_node"]["nice"] == cfg["nodes"]["lwr_driver"]["nice"] == -10
    assert cfg["nodes"]["robot_recorder"]["nice"] == 0
    command = process_command("dmp_node", cfg["nodes"]["dmp_node"], {}, tmp_path)
    assert (command[:3] == [command[0], "-n", "-10"]) is can_renice(-10)
    plain = process_command("robot_recorder", cfg["nodes"]["robot_recorder"], {}, tmp_path)
    assert Path(plain[0]).name == "robot_recorder"
    params = node_parameters("bag_replay", cfg["nodes"]["bag_replay"], True, None)
    assert "use_sim_time" not in params
    assert node_parameters("dmp_node", cfg["nodes"]["dmp_node"], True, None)["use_sim_time"]


def test_cpu_accounting_counts_this_process_and_the_whole_machine():
    """The real-time table's CPU columns (Linux): while this process burns 0.3 s of CPU, its
    CPU time grows by that, the machine's busy time by at least that, and busy + idle + steal
    by the wall time on every CPU; the time spent waiting for a CPU never goes back. Each
    figure is counted in clock ticks: one tick per CPU either side."""
    import os

    from dmp_handover.orchestration.processes import (
        machine_cpu_seconds,
        process_cpu_seconds,
        process_wait_seconds,
    )

    pid, cpus, tick = os.getpid(), os.cpu_count(), 1.0 / os.sysconf("SC_CLK_TCK")

    def sample():
        return (process_cpu_seconds(pid), machine_cpu_seconds(), process_wait_seconds(pid),
                time.monotonic())  # fmt: skip

    cpu0, machine0, wait0, t0 = sample()
    deadline = time.process_time() + 0.3
    while time.process_time() < deadline:
        pass
    cpu1, machine1, wait1, t1 = sample()
    slack = 2 * cpus * tick
    assert cpu1 - cpu0 >= 0.3 - 2 * tick
    assert machine1["busy"] - machine0["busy"] >= cpu1 - cpu0 - slack
    total = sum(machine1[k] - machine0[k] for k in ("busy", "idle", "steal"))
    assert total == pytest.approx((t1 - t0) * cpus, abs=slack + 0.01 * cpus)
    assert 0.0 <= wait0 <= wait1
    assert process_wait_seconds(2**22 + 12345) is None  # no such process


def test_parameters_come_from_files_then_config_then_overrides(tmp_path):
    params = tmp_path / "p.yaml"
    params.write_text(yaml.safe_dump({
        "/**": {"ros__parameters": {"goal_timeout_s": 0.3}},
        "my_dmp": {"ros__parameters": {"rate_hz": 250.0, "safety": {"max_tool_speed": 0.5}}},
        "someone_else": {"ros__parameters": {"rate_hz": 1.0}},
    }))  # fmt: skip
    cfg = load_graph_config({"nodes": {"my_dmp": {
        "executable": "dmp_node", "params_file": str(params),
        "parameters": {"rate_hz": 400, "auto_start": False},
    }}})  # fmt: skip
    values = node_parameters("my_dmp", cfg["nodes"]["my_dmp"], True, {"auto_start": True})
    assert values["goal_timeout_s"] == 0.3  # /** applies to every node
    assert values["safety.max_tool_speed"] == 0.5  # nested mappings are dotted names
    assert values["rate_hz"] == 400.0 and isinstance(values["rate_hz"], float)  # typed as declared
    assert values["auto_start"] is True  # overrides win
    assert values["use_sim_time"] is True


# ---------------------------------------------------------------------------------- in-process
def _demo_like_overrides(tmp_path, clock_step=0.002):
    return {
        "bag_replay": {"bag": str(_bundled_bag()), "deterministic": True, "autoplay": False,
                       "clock_step": clock_step, "delay_s": 0.0},
        "dmp_node": {"auto_start": False},
        "robot_recorder": {"output": str(tmp_path / "robot")},
    }  # fmt: skip


def test_in_process_graph_is_deterministic_on_stepped_time(tmp_path):
    """Two runs of the same steps give the same setpoints, bit for bit: nothing depends on the
    wall clock or on the machine's speed."""
    traces = []
    for run in range(2):
        overrides = _demo_like_overrides(tmp_path / str(run))
        with build_graph(overrides=overrides, isolated=True) as graph:
            assert set(graph.nodes) >= set(NODE_MODULES)
            # 1.2 s of the recording, dmp/start after 0.9 s (about when the receiver moves)
            traces.append(replay_setpoints(graph, steps=600, start_step=450))
    assert len(traces[0]) > 50  # the arm was commanded
    np.testing.assert_array_equal(traces[0], traces[1])


def test_isolated_graph_hears_no_other_participant():
    """A deterministic run must not take messages from another ROS process on its domain."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock

    outsider_context = Context()
    rclpy.init(context=outsider_context)
    outsider = Node("outsider", context=outsider_context)
    clock = outsider.create_publisher(Clock, "/clock", 10)
    try:
        with build_graph(nodes=["lwr_driver"], isolated=True) as graph:
            driver = graph.node("lwr_driver")
            for k in range(50):
                clock.publish(Clock(clock=rclpy.time.Time(seconds=100.0 + k).to_msg()))
                graph.spin_once(0.02)
            assert driver.get_clock().now().nanoseconds == 0  # never got the outsider's /clock
            assert driver.count_publishers("/clock") == 0
    finally:
        outsider.destroy_node()
        rclpy.shutdown(context=outsider_context)


def test_remappings_and_names_apply_in_process(tmp_path):
    cfg = load_graph_config()
    driver = cfg["nodes"]["lwr_driver"]
    cfg["nodes"] = {"arm": {**driver, "remappings": {"joint_states": "/arm/js"}}}
    with build_graph(cfg) as graph:
        node = graph.node("arm")
        assert node.get_name() == "arm"
        assert "/arm/js" in {p.topic_name for p in node.publishers}
        assert node.get_parameter("use_sim_time").value is True
    with pytest.raises(InputError, match="unknown node"):
        build_graph(nodes=["no_such_node"])


# ---------------------------------------------------------------------------------- processes
def test_one_process_per_node_starts_and_stops_cleanly(tmp_path):
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    context = Context()
    rclpy.init(context=context)
    observer = Node("orchestration_test_observer", context=context)
    graph = build_graph(nodes=["lwr_driver", "dmp_node"], processes=True, workdir=tmp_path,
                        overrides={"dmp_node": {"auto_start": False}})  # fmt: skip
    try:
        deadline = time.monotonic() + 45.0  # start-up on 2 busy cores: a time-out, not a speed
        names: set[str] = set()
        while time.monotonic() < deadline and not {"lwr_driver", "dmp_node"} <= names:
            names |= {n for n, _ in observer.get_node_names_and_namespaces()}
            assert all(graph.running().values()), _logs(graph)
            time.sleep(0.2)
        assert {"lwr_driver", "dmp_node"} <= names, _logs(graph)
        params = yaml.safe_load((tmp_path / "dmp_node.params.yaml").read_text())
        assert params["dmp_node"]["ros__parameters"]["auto_start"] is False
    finally:
        codes = graph.shutdown()
        observer.destroy_node()
        rclpy.shutdown(context=context)
    assert codes == {"lwr_driver": 0, "dmp_node": 0}, _logs(graph)
    for log in graph.logs.values():
        assert "Traceback" not in log.read_text()


def _logs(graph) -> str:
    return "\n".join(f"--- {n}\n{p.read_text()}" for n, p in graph.logs.items() if p.exists())


# ---------------------------------------------------------------------------------- the demo
@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    # the synthetic demonstration: these tests check the model-based behaviour (the default
    # bag of `dmp-handover demo` is the real bags/kth demonstration)
    return run_demo(_bundled_bag(), out, progress=False, quiet=True)


@pytest.mark.slow
def test_demo_writes_the_contract_outputs(demo):
    out = demo.out_dir
    data = json.loads((out / "metrics.json").read_text())
    assert set(data) >= {"demo", "results"} and len(data["results"]) == 1
    row = data["results"][0]
    assert CONTRACT_FIELDS <= set(row)
    assert row["formulation"] in {"original", "bio", "decoupled", "decoupled_kv"}
    assert (out / "robot" / "metadata.yaml").is_file()
    from dmp_handover.recordings import read_topics

    recorded = set(read_topics(out / "robot"))
    assert {"/joint_states", "/lwr/ee_pose", "/lwr/joint_trajectory"} <= recorded
    assert {p.name for p in out.glob("*.png")} >= {"demo_tool_path.png", "demo_joints.png"}


@pytest.mark.slow
def test_demo_robot_reaches_the_hand_along_the_evaluated_path(demo):
    """End to end on the bundled demonstration, deterministic mode.

    The robot runs the same DMP as ``evaluate`` from the same start; it sees the giver's hand
    through the Kinect skeleton (latency, noise, One Euro filter) instead of the mocap marker,
    and its tool lags its setpoints by the arm's limits, so its path differs from evaluate's by
    a few millimetres to centimetres: the issue's bounds are 3 cm at the exchange and 2 cm RMS.
    """
    row = demo.metrics["results"][0]
    summary = (f"final error {row['final_error_m']:.4f} m, RMS to evaluate "
               f"{row['rmse_vs_evaluate_m']:.4f} m, RMSE to the receiver {row['rmse_m']:.4f} m")
    assert row["final_error_m"] < 0.03, summary
    assert row["rmse_vs_evaluate_m"] < 0.02, summary


@pytest.mark.slow
def test_demo_robot_stays_within_its_joint_limits(demo):
    from dmp_handover.kinematics import LwrKinematics

    k = LwrKinematics()
    q = demo.run.joints
    assert q.shape[0] > 100
    assert np.all(q >= k.lower - 1e-9) and np.all(q <= k.upper + 1e-9)
    dq = np.abs(np.diff(q, axis=0)) / np.diff(demo.run.t_joints)[:, None]
    assert np.all(dq <= k.velocity_limit * (1 + 1e-6) + 1e-9)
    assert demo.metrics["results"][0]["dmp_late_cycles"] == 0  # deterministic: never late


#: Metrics of the wall clock (they differ between any two runs).
WALL_FIELDS = {"wall_time_s", "dmp_rate_wall_hz"}


@pytest.mark.slow
def test_demo_is_the_same_through_the_executor(demo, tmp_path):
    """The deterministic demo dispatched directly (the default) gives the result that rclpy's
    executor over in-process DDS gives, to the last bit: the tool path, the joints and every
    metric but the wall-clock ones."""
    by_executor = run_demo(_bundled_bag(), tmp_path, progress=False, figures=False, quiet=True,
                           dispatch="executor")  # fmt: skip
    direct, executor = demo.metrics["results"][0], by_executor.metrics["results"][0]
    assert set(direct) == set(executor)
    assert {k: v for k, v in direct.items() if k not in WALL_FIELDS} == {
        k: v for k, v in executor.items() if k not in WALL_FIELDS
    }
    for name in demo.run.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(demo.run, name), getattr(by_executor.run, name))


@pytest.mark.slow
def test_demo_robot_bag_holds_exact_cdr(demo):
    """Every recorded message decodes with rosbags, which checks the CDR length (rclpy's
    serialize_message pads a JointState without efforts by 4 bytes)."""
    from dmp_handover.recordings import iter_raw_messages
    from dmp_handover.recordings.bag import jazzy_typestore

    store = jazzy_typestore()
    counts: dict[str, int] = {}
    for raw in iter_raw_messages(demo.out_dir / "robot"):
        store.deserialize_cdr(raw.data, raw.msgtype)
        counts[raw.topic] = counts.get(raw.topic, 0) + 1
    assert counts["/joint_states"] == len(demo.run.t_joints) > 1000


def test_demo_refuses_a_missing_bag(tmp_path):
    with pytest.raises(InputError, match="no such recording"):
        run_demo(tmp_path / "nope", tmp_path / "out", progress=False, quiet=True)
    with pytest.raises(InputError, match="dispatch"):
        run_demo(None, tmp_path / "out", progress=False, quiet=True, dispatch="threads")
    config = load_graph_config(None)
    config["demo"]["realtime_clock"] = "gps"
    expected = r"demo\.realtime_clock: expected one of system, recording"
    with pytest.raises(InputError, match=expected):
        run_demo(None, tmp_path / "out", config=config, mode="realtime", progress=False,
                 quiet=True)  # fmt: skip


@pytest.mark.slow
@pytest.mark.xfail(
    strict=False,
    reason="the live graph's timing is the shared 2-core machine's: under load a control "
    "period of over 100 ms happens (docs/performance.md, 'The live graph'), and the start is "
    "judged against the longest period of the run",
)
def test_realtime_demo_starts_at_the_receivers_onset(tmp_path):
    """``demo --realtime``: one process per node on the system clock (no /clock). The replay
    starts holding the recording's start; once the nodes are discovered the demo schedules it
    and dmp_node's start at the receiver's onset on the same clock, so the start finds the
    driver's joint states and the hand, and the robot's recording is read back on the
    recording's time line (the replay's log gives the mapping). Timing is the machine's: only
    the start and the stream are judged."""
    result = run_demo(_bundled_bag(), tmp_path / "rt", mode="realtime", progress=False,
                      figures=False, quiet=True)  # fmt: skip
    row = result.metrics["results"][0]
    assert row["mode"] == "realtime" and row["realtime_clock"] == "system"
    # dmp_node starts the motion at its first control cycle at or after the onset (its
    # start_time_s), and its first setpoint is the next cycle's: at most two periods after
    # the onset, the longest period the loop had (node clock)
    delay = row["motion_start_s"] - row["receiver_onset_s"]
    assert -1e-9 <= delay <= 2.0 * row["dmp_period_max_s"] + 1e-6, row
    assert row["dmp_cycles"] > 0 and len(result.run.t_joints) > 100
