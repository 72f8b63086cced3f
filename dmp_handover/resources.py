"""Where the package's files are: config, bundled recordings, the robot model.

Works from a source checkout, a ``pip install -e``, a ``pip install`` and a colcon install
(``share/dmp_handover``).
"""

from __future__ import annotations

import os
from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent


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
    """The ``config/`` directory (YAML parameters, the default learned DMP)."""
    return _first_existing("config")


def bags_dir() -> Path:
    """The ``bags/`` directory of bundled recordings."""
    return _first_existing("bags")


def config_file(name: str) -> Path:
    """A file in ``config/`` by name, e.g. ``config_file("dmp_default.yaml")``."""
    path = config_dir() / name
    if not path.exists():
        raise FileNotFoundError(f"config file '{name}' not found in {config_dir()}")
    return path
