"""The graph configuration: ``dmp_handover/data/graph.yaml``, ROS 2 parameter files and the
parameters each node gets (see docs/ros_graph.md)."""

from __future__ import annotations

import copy
import importlib
import inspect
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import yaml

from dmp_handover.errors import InputError

#: Executable name -> module that defines its node class (the console scripts of setup.py).
NODE_MODULES: dict[str, str] = {
    "bag_replay": "dmp_handover.nodes.bag_replay",
    "skeleton_adapter": "dmp_handover.nodes.skeleton_adapter",
    "dmp_node": "dmp_handover.nodes.dmp_node",
    "lwr_driver": "dmp_handover.nodes.lwr_driver",
    "robot_recorder": "dmp_handover.nodes.recorder",
}
DEFAULT_GRAPH_FILE = "graph.yaml"
#: The lwr_driver parameter holding its initial joint positions (rad).
DRIVER_INITIAL_POSTURE = "initial_posture"
#: Bound on the callbacks one :meth:`Graph.spin_until_idle` may run (a graph that never goes

def _load_yaml(text: str) -> Any:
    """``yaml.safe_load`` with libyaml's parser when PyYAML has it (the same safe constructor
    and resolver; 10-20x faster: a parameter file in 0.3 ms instead of 5)."""
    return yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))


def load_graph_config(config: Mapping[str, Any] | str | Path | None = None) -> dict[str, Any]:
    """The graph configuration as a dictionary, checked.

    Parameters
    ----------
    config : mapping, path or None
        A dictionary shaped like ``dmp_handover/data/graph.yaml``, a path to such a YAML file
        (its relative ``params_file`` names resolved beside it, else in ``config/``), or None
        for the bundled one.

    Returns
    -------
    dict
        A deep copy with ``nodes`` (name -> node entry), ``use_sim_time`` and ``demo``.

    Raises
    ------
    InputError
        If the file cannot be read or an entry is malformed (the message names it).
    """
    from dmp_handover.resources import config_dir, data_file

    if config is None:
        config = data_file(DEFAULT_GRAPH_FILE)
    if isinstance(config, str | Path):
        path = Path(config)
        try:
            data = _load_yaml(path.read_text())
        except (OSError, yaml.YAMLError) as exc:
            raise InputError(f"graph config {path}: cannot be read ({exc})") from exc
        base_dir = path.parent
    else:
        data = copy.deepcopy(dict(config))
        base_dir = config_dir()
    if not isinstance(data, dict) or not isinstance(data.get("nodes"), dict) or not data["nodes"]:
        raise InputError("graph config: expected a mapping with a non-empty 'nodes' mapping")
    nodes = {}
    for name, entry in data["nodes"].items():
        entry = {} if entry is None else entry
        if not isinstance(entry, dict):
            raise InputError(f"graph config: node '{name}' must be a mapping")
        keys = {"executable", "module", "params_file", "params_files", "parameters", "remappings",
                "nice"}
        unknown = set(entry) - keys
        if unknown:
            raise InputError(f"graph config: node '{name}' has unknown keys {sorted(unknown)}")
        executable = entry.get("executable", name)
        if "module" not in entry and executable not in NODE_MODULES:
            raise InputError(
                f"graph config: node '{name}': unknown executable '{executable}' (one of "
                f"{', '.join(NODE_MODULES)}, or give 'module')"
            )
        parameters = entry.get("parameters") or {}
        remappings = entry.get("remappings") or {}
        if not isinstance(parameters, dict) or not isinstance(remappings, dict):
            raise InputError(f"graph config: node '{name}': parameters and remappings are mappings")
        files = entry.get("params_file") or entry.get("params_files") or []
        params_files = []
        for item in [files] if isinstance(files, str | Path) else list(files):
            path = Path(item)
            if not path.is_absolute():  # beside the graph file, else a shipped parameter file
                path = base_dir / path if (base_dir / path).is_file() else config_dir() / path
            if not path.is_file():
                raise InputError(f"graph config: node '{name}': params_file {path} not found")
            params_files.append(path)
        nice = entry.get("nice", 0)
        if isinstance(nice, bool) or not isinstance(nice, int) or not -20 <= nice <= 19:
            raise InputError(f"graph config: node '{name}': nice must be an integer in -20..19 "
                             f"(the process's niceness), got {nice!r}")  # fmt: skip
        nodes[str(name)] = {
            "executable": executable,
            "nice": nice,
            "module": entry.get("module", NODE_MODULES.get(executable)),
            "params_files": params_files,
            "parameters": dict(parameters),
            "remappings": {str(k): str(v) for k, v in remappings.items()},
        }
    return {
        "nodes": nodes,
        "use_sim_time": bool(data.get("use_sim_time", False)),
        "demo": dict(data.get("demo") or {}),
    }


def _flatten(values: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested parameter mappings as ROS names: ``{"safety": {"jerk": 0.0}}`` -> ``safety.jerk``."""
    flat: dict[str, Any] = {}
    for key, value in values.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(_flatten(value, name + "."))
        else:
            flat[name] = value
    return flat


def params_from_file(path: Path, node_name: str) -> dict[str, Any]:
    """The ``ros__parameters`` of ``node_name`` (and of ``/**``) in a ROS 2 parameter file."""
    try:
        data = _load_yaml(Path(path).read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise InputError(f"params_file {path}: cannot be read ({exc})") from exc
    values: dict[str, Any] = {}
    for key in ("/**", node_name, "/" + node_name, "/**/" + node_name):
        section = data.get(key) if isinstance(data, dict) else None
        if isinstance(section, dict):
            values.update(_flatten(section.get("ros__parameters") or {}))
    return values


def node_class(module_name: str) -> type:
    """The ``rclpy.node.Node`` subclass a node module defines (``module:Class`` also accepted).

    Raises
    ------
    InputError
        If the module cannot be imported or defines no (or several) node classes.
    """
    from rclpy.node import Node

    module_name, _, class_name = module_name.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise InputError(f"node module {module_name}: cannot be imported ({exc})") from exc
    if class_name:
        return getattr(module, class_name)
    classes = [
        obj for obj in vars(module).values()
        if inspect.isclass(obj) and issubclass(obj, Node) and obj.__module__ == module.__name__
    ]  # fmt: skip
    if len(classes) != 1:
        raise InputError(
            f"node module {module_name}: expected one Node subclass, found "
            f"{[c.__name__ for c in classes]} (write 'module: {module_name}:ClassName')"
        )
    return classes[0]


def _typed(value: Any, default: Any) -> Any:
    """A YAML value converted to the ROS type of a declared default (int 500 -> 500.0)."""
    if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if isinstance(value, list) and value and any(isinstance(v, float) for v in value):
        return [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value]
    if isinstance(value, Path):
        return str(value)
    return value


#: The executable that publishes ``/clock``: the graph's ``use_sim_time`` is not given to it (as
#: ``ros2 bag play --clock`` runs on the wall clock); on simulated time it would only take back
#: every ``/clock`` message it sends, a callback per control period for nothing.
CLOCK_SOURCE = "bag_replay"


def node_parameters(
    name: str, entry: Mapping[str, Any], use_sim_time: bool, overrides: Mapping[str, Any] | None
) -> dict[str, Any]:
    """The parameters one node gets: params_file, then ``parameters``, then ``overrides``."""
    values: dict[str, Any] = {}
    for path in entry.get("params_files", ()):
        values.update(params_from_file(path, name))
    values.update(_flatten(entry.get("parameters") or {}))
    values.update(_flatten(overrides or {}))
    if use_sim_time and entry.get("executable") != CLOCK_SOURCE:
        values.setdefault("use_sim_time", True)
    declared = declared_defaults(str(entry["module"])) or {}
    return {k: _typed(v, declared.get(k)) for k, v in values.items()}


def declared_defaults(module_name: str) -> dict[str, Any] | None:
    """Parameter name -> default of the ``ParameterSpec`` tables a node module defines."""
    from dmp_handover.nodes._runtime import ParameterSpec

    try:
        module = importlib.import_module(module_name.partition(":")[0])
    except ImportError:
        return None
    defaults: dict[str, Any] = {}
    for value in vars(module).values():
        if isinstance(value, tuple) and value and all(isinstance(v, ParameterSpec) for v in value):
            defaults.update({spec.name: spec.default for spec in value})
    return defaults


def iter_node_modules() -> Iterator[tuple[str, str]]:
    """``(executable, module)`` of every node executable of the package."""
    yield from NODE_MODULES.items()

