"""DMP files: human-readable YAML with the parameters, weights and demonstration.

Layout (``format: dmp_handover.dmp``, ``version: 1``)::

    formulation: decoupled
    parameters: {n_basis: 50, K: 150.0, D: 24.49, alpha: 4.0, mu: [0.7], sigma: [0.05],
                 kv: 0.0, tau: 1.0}
    start: [..]          # x0 of the demonstration, one value per dimension
    goal: [..]           # goal of the demonstration
    weights: [[..], ..]  # d rows of n_basis forcing-term weights (eq 2, 8)
    demonstration: {t: [..], y: [[..], ..], one_dimensional: false}
    metadata: {..}       # free: source recording, frame, units, ...

Floats are written with Python's shortest round-trip representation, so a save/load round
trip is exact.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from dmp_handover.dmp.parameters import check_parameters
from dmp_handover.errors import InputError

if TYPE_CHECKING:  # annotations only: the model imports this module
    from dmp_handover.dmp.model import DMP

FORMAT = "dmp_handover.dmp"
VERSION = 1


def _plain(value: Any) -> Any:
    """numpy values to plain Python (lists of floats) for YAML."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def dmp_to_dict(dmp: DMP) -> dict[str, Any]:
    """The DMP as plain data (see the module docstring for the layout)."""
    data: dict[str, Any] = {
        "format": FORMAT,
        "version": VERSION,
        "formulation": dmp.formulation,
        "n_dims": dmp.n_dims,
        "parameters": {
            "n_basis": dmp.n_basis, "K": dmp.K, "D": dmp.D, "alpha": dmp.alpha,
            "mu": dmp.mu, "sigma": dmp.sigma, "kv": dmp.kv, "tau": dmp.tau,
        },
        "start": dmp.x0,
        "goal": dmp.goal,
        "weights": dmp.weights,
        "metadata": dict(dmp.metadata),
    }
    if dmp.demo_t is not None and dmp.demo_y is not None:
        data["demonstration"] = {
            "t": dmp.demo_t, "y": dmp.demo_y, "one_dimensional": dmp.one_dimensional,
        }
    return _plain(data)


def dmp_fields_from_dict(data: Mapping[str, Any], source: str = "DMP data") -> dict[str, Any]:
    """The fields of a DMP (``DMP(**fields)``, what ``DMP.from_dict`` does) from
    :func:`dmp_to_dict`'s output, checked.

    Raises
    ------
    InputError
        (a ValueError) naming ``source`` and the missing or invalid field.
    """
    def fail(what: str) -> InputError:
        return InputError(f"{source}: {what}")

    if not isinstance(data, Mapping):
        raise fail(f"expected a mapping with format '{FORMAT}', got {type(data).__name__}")
    if data.get("format") != FORMAT:
        raise fail(f"expected format '{FORMAT}', got {data.get('format')!r}")
    if data.get("version") != VERSION:
        raise fail(f"unsupported version {data.get('version')!r} (this reads {VERSION})")
    try:
        params = data["parameters"]
        x0 = np.asarray(data["start"], dtype=float)
        goal = np.asarray(data["goal"], dtype=float)
        weights = np.asarray(data["weights"], dtype=float)
        tau = float(params["tau"])
        n_dims = x0.shape[0] if x0.ndim == 1 else -1
        checked = check_parameters(
            data["formulation"], params["n_basis"], params["K"], params["D"], params["alpha"],
            params["mu"], params["sigma"], params["kv"], max(n_dims, 1),
        )
    except KeyError as exc:
        raise fail(f"missing field {exc}") from None
    except (TypeError, ValueError) as exc:
        raise fail(f"invalid field: {exc}") from None
    if x0.ndim != 1 or goal.shape != x0.shape:
        raise fail(f"start and goal must be lists of equal length, got {x0.shape}, {goal.shape}")
    if weights.shape != (x0.shape[0], checked["n_basis"]):
        raise fail(f"weights must be {x0.shape[0]} x {checked['n_basis']}, got {weights.shape}")
    if not (np.all(np.isfinite(x0)) and np.all(np.isfinite(goal)) and np.all(np.isfinite(weights))):
        raise fail("start, goal and weights must be finite")
    if not (tau > 0 and np.isfinite(tau)):
        raise fail(f"parameters.tau must be positive, got {tau}")
    demo_t = demo_y = None
    one_dimensional = False
    demo = data.get("demonstration")
    if demo is not None:
        try:
            demo_t = np.asarray(demo["t"], dtype=float)
            demo_y = np.asarray(demo["y"], dtype=float)
            one_dimensional = bool(demo.get("one_dimensional", False))
        except (KeyError, TypeError, ValueError) as exc:
            raise fail(f"invalid demonstration: {exc}") from None
        if demo_t.ndim != 1 or demo_y.shape != (demo_t.shape[0], x0.shape[0]):
            raise fail("demonstration.t and demonstration.y have inconsistent shapes")
    metadata = data.get("metadata") or {}
    if not isinstance(metadata, Mapping):
        raise fail("metadata must be a mapping")
    return dict(
        tau=tau, x0=x0, goal=goal, weights=weights, demo_t=demo_t, demo_y=demo_y,
        one_dimensional=one_dimensional, metadata=dict(metadata), **checked,
    )


def save_dmp(dmp: DMP, path: Path) -> Path:
    """Write ``dmp`` to ``path`` as YAML; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = yaml.safe_dump(dmp_to_dict(dmp), sort_keys=False, default_flow_style=None, width=100)
    header = "# Dynamic Movement Primitive learned by dmp_handover (see dmp_handover.dmp.io)\n"
    path.write_text(header + text)
    return path


#: libyaml's safe loader where PyYAML has it (10x faster on a DMP file), else the Python one.
_SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def read_dmp_fields(path: Path) -> dict[str, Any]:
    """The fields of the DMP in a YAML file (``DMP(**fields)``, what ``DMP.load`` does).

    Raises
    ------
    InputError
        (a ValueError) naming the file: missing, unreadable, not YAML, or not a DMP.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"DMP file {path}: cannot read it ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise InputError(
            f"DMP file {path}: not a text file (byte {exc.start} is not UTF-8); expected the "
            "YAML that DMP.save or `dmp-handover learn` writes"
        ) from None
    try:
        data = yaml.load(text, Loader=_SAFE_LOADER)
    except yaml.YAMLError as exc:
        where = getattr(exc, "problem_mark", None)
        at = f" at line {where.line + 1}" if where is not None else ""
        raise InputError(f"DMP file {path}: not valid YAML{at}") from None
    return dmp_fields_from_dict(data, source=f"DMP file {path}")
