"""Building and running the dmp_handover node graph from Python, without launch files.

:func:`build_graph` reads a graph configuration (``dmp_handover/data/graph.yaml`` by default:
node names, executables, parameter files, parameters, remappings) and creates the nodes

- in this process, every node in one ``SingleThreadedExecutor`` of one ``Context``
  (:class:`Graph`), or run by a :class:`DirectDispatcher` (``direct=True``), which calls the
  nodes' callbacks itself in the executor's order and passes their messages without DDS, or
- one process per node (``processes=True``, :class:`ProcessGraph`), each started like
  ``ros2 run dmp_handover <executable>`` in its own process group and stopped with SIGINT.

Users can import it in their own scripts::

    from dmp_handover.orchestration import build_graph

    with build_graph(overrides={"bag_replay": {"bag": "bags/seq01"}}) as graph:
        graph.spin_for(10.0)

:func:`run_demo` is ``dmp-handover demo``: the recording is replayed in deterministic mode (the
replay advances simulated time by a fixed step and the graph then runs until no callback is
ready, so the result does not depend on the machine's speed; the callbacks are dispatched
directly, about 10x faster than through the executor and with the same result), the robot is
recorded, compared with the recorded receiver (the metrics of docs/metrics.md), and figures
are written. The real-time mode runs one process per node over DDS.

One job per module:

- :mod:`~dmp_handover.orchestration.config`: ``graph.yaml``, parameter files, the parameters
  each node gets;
- :mod:`~dmp_handover.orchestration.cdr`: the CDR bytes DDS carries (:func:`serialize_cdr`);
- :mod:`~dmp_handover.orchestration.dispatch`: deterministic dispatch (:class:`DirectDispatcher`);
- :mod:`~dmp_handover.orchestration.graph`: :class:`Graph` and :func:`build_graph`;
- :mod:`~dmp_handover.orchestration.processes`: :class:`ProcessGraph` (one process per node);
- :mod:`~dmp_handover.orchestration.demo`, :mod:`~dmp_handover.orchestration.realtime`,
  :mod:`~dmp_handover.orchestration.results`: ``dmp-handover demo`` (deterministic and
  real-time runs, the robot's run read back, its metrics and figures).
"""

from dmp_handover.orchestration.cdr import serialize_cdr
from dmp_handover.orchestration.config import (
    DEFAULT_GRAPH_FILE,
    DRIVER_INITIAL_POSTURE,
    NODE_MODULES,
    declared_defaults,
    iter_node_modules,
    load_graph_config,
    node_class,
    node_parameters,
    params_from_file,
)
from dmp_handover.orchestration.demo import DemoResult, DemoSetup, demo_setup, run_demo
from dmp_handover.orchestration.dispatch import (
    MAX_CALLBACKS_PER_IDLE,
    DirectDispatcher,
    executor_batch,
    run_until_idle,
)
from dmp_handover.orchestration.graph import Graph, build_graph
from dmp_handover.orchestration.processes import STOP_TIMEOUT_S, ProcessGraph, executable_path
from dmp_handover.orchestration.realtime import READY_TOPICS
from dmp_handover.orchestration.results import RobotRun, format_demo_metrics, read_robot_run

__all__ = [
    "DEFAULT_GRAPH_FILE",
    "DRIVER_INITIAL_POSTURE",
    "MAX_CALLBACKS_PER_IDLE",
    "NODE_MODULES",
    "READY_TOPICS",
    "STOP_TIMEOUT_S",
    "DemoResult",
    "DemoSetup",
    "DirectDispatcher",
    "Graph",
    "ProcessGraph",
    "RobotRun",
    "build_graph",
    "declared_defaults",
    "demo_setup",
    "executable_path",
    "executor_batch",
    "format_demo_metrics",
    "iter_node_modules",
    "load_graph_config",
    "node_class",
    "node_parameters",
    "params_from_file",
    "read_robot_run",
    "run_demo",
    "run_until_idle",
    "serialize_cdr",
]
