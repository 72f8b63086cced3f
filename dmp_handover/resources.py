"""Where the package's files are: ROS parameter files, data, bundled recordings, the robot model.

- ``config/``: ROS 2 parameter files only (``--params-file``; each keyed ``/**/<node>:``), in
  the source tree and in ``share/dmp_handover/config``;
- ``dmp_handover/data/``: the package's other YAML (the graph configuration ``graph.yaml``, the
  default learned DMP ``dmp_default.yaml``), installed with the Python package;
- ``urdf/``: the robot model (``share/dmp_handover/urdf`` of an install; the package's
  ``kinematics/urdf`` in a source tree).

Works from a source checkout, a ``pip install -e``, a ``pip install`` and a colcon install
(``share/dmp_handover``).
"""

from __future__ import annotations

import os
from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent
_DATA_DIR = _PACKAGE_DIR / "data"


def _candidates(name: str) -> list[Path]:
    found = [_PACKAGE_DIR.parent / name]  # source checkout / editable install
    try:
        from ament_index_python.packages import get_package_share_directory

        found.append(Path(get_package_share_directory("dmp_handover")) / name)
    except Exception:  # noqa: BLE001 - ament index absent or AMENT_PREFIX_PATH unset
        pass
    prefix = os.environ.get("VIRTUAL_ENV")
    if prefix:
        found.append(Path(prefix) / "share" / "dmp_handover" / name)
    return found


def _first_existing(name: str) -> Path:
    for path in _candidates(name):
        if path.exists():
            return path
    raise FileNotFoundError(
        f"dmp_handover resource '{name}' not found; looked in "
        + ", ".join(str(p) for p in _candidates(name))
    )


def config_dir() -> Path:
    """The ``config/`` directory: the nodes' ROS 2 parameter files."""
    return _first_existing("config")


def bags_dir() -> Path:
    """The ``bags/`` directory of bundled recordings."""
    return _first_existing("bags")


def data_dir() -> Path:
    """``dmp_handover/data``: the graph configuration and the default learned DMP."""
    return _DATA_DIR


def data_file(name: str) -> Path:
    """A file of ``dmp_handover/data`` by name, e.g. ``data_file("graph.yaml")``."""
    path = _DATA_DIR / name
    if not path.is_file():
        raise FileNotFoundError(f"data file '{name}' not found in {_DATA_DIR}")
    return path


def config_file(name: str) -> Path:
    """A file by name: a parameter file of ``config/`` (``config_file("safety.yaml")``), or
    else a file of ``dmp_handover/data`` (``config_file("dmp_default.yaml")``, where it was
    before ``config/`` held parameter files only).

    Raises
    ------
    FileNotFoundError
        If neither has it.
    """
    try:
        path = config_dir() / name
    except FileNotFoundError:
        path = None
    if path is not None and path.is_file():
        return path
    if (_DATA_DIR / name).is_file():
        return _DATA_DIR / name
    raise FileNotFoundError(f"config file '{name}' not found in config/ nor in {_DATA_DIR}")


def urdf_file(name: str = "lwr4plus.urdf") -> Path:
    """The robot model: ``share/dmp_handover/urdf/<name>`` of an install, else the copy the
    Python package carries (``dmp_handover/kinematics/urdf``, which the kinematics load)."""
    for path in _candidates("urdf"):
        if (path / name).is_file() and path.parent != _PACKAGE_DIR.parent:
            return path / name
    path = _PACKAGE_DIR / "kinematics" / "urdf" / name
    if not path.is_file():
        raise FileNotFoundError(f"robot model '{name}' not found in {path.parent}")
    return path
