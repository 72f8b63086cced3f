"""The DMP a controller runs: its file, its gains as parameters, its exchange offset.

The node-parameter view of a learned :class:`~dmp_handover.dmp.DMP` (one value per gain for
all dimensions, ``D = 0`` for critical damping), relearning with changed gains
(:meth:`DMP.with_parameters`) and the offset between the giver's and the taker's hands at the
exchange that the DMP file may carry (``metadata["exchange_offset"]``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from dmp_handover.dmp import DMP
from dmp_handover.resources import config_file

DEFAULT_DMP_FILE = "dmp_default.yaml"
#: Parameters that change the DMP itself: relearned by ``DMP.with_parameters`` between motions.
DMP_PARAMETERS = ("formulation", "K", "D", "alpha", "mu", "sigma", "kv")
#: Key of the exchange offset in a DMP file's metadata.
EXCHANGE_OFFSET_KEY = "exchange_offset"


def formulation_label(dmp: DMP) -> str:
    """The name of what ``dmp`` runs: its formulation, ``decoupled_kv`` if decoupled with kv > 0."""
    if dmp.formulation == "decoupled" and float(dmp.kv) > 0.0:
        return "decoupled_kv"
    return str(dmp.formulation)


def _uniform(value: object, name: str) -> float:
    """A per-dimension DMP value as one scalar parameter (its dimensions must agree)."""
    array = np.atleast_1d(np.asarray(value, dtype=float))
    if not np.allclose(array, array[0]):
        raise ValueError(
            f"dmp_file: {name} differs between dimensions ({array.tolist()}); the controller "
            "exposes one value for all dimensions"
        )
    return float(array[0])


def gains_of(dmp: DMP) -> dict[str, object]:
    """The parameter view of a DMP's gains (``D = 0`` stands for critical damping)."""
    K = float(dmp.K)
    D = float(dmp.D)
    return {
        "formulation": str(dmp.formulation),
        "K": K,
        "D": 0.0 if math.isclose(D, 2.0 * math.sqrt(K), rel_tol=1e-9) else D,
        "alpha": float(dmp.alpha),
        "mu": _uniform(dmp.mu, "mu"),
        "sigma": _uniform(dmp.sigma, "sigma"),
        "kv": float(dmp.kv),
    }


def relearn(dmp: DMP, gains: dict[str, object]) -> DMP:
    """``dmp`` relearned with the gains that differ from its own (the same object if none)."""
    current = gains_of(dmp)
    changes = {k: v for k, v in gains.items() if k in current and v != current[k]}
    if not changes:
        return dmp
    if "D" in changes or "K" in changes:
        D = float(gains.get("D", current["D"]))
        changes["D"] = None if D == 0.0 else D
    return dmp.with_parameters(**changes)


def resolve_dmp_file(value: str) -> Path:
    """The DMP file a ``dmp_file`` parameter names (empty: the bundled default)."""
    return config_file(DEFAULT_DMP_FILE) if not value else Path(value).expanduser()


def load_dmp_file(path: Path) -> DMP:
    """Load a 3-D DMP (ValueError naming the file otherwise, or naming a bad exchange offset)."""
    try:
        dmp = DMP.load(path)
    except UnicodeDecodeError as exc:  # a binary file: the decoder's message names no file
        raise ValueError(f"dmp_file {path}: not a text (YAML) file ({exc.reason})") from None
    if dmp.n_dims != 3:
        raise ValueError(f"dmp_file {path}: expected a 3-D (x, y, z) DMP, got {dmp.n_dims}-D")
    try:
        exchange_offset_of(dmp)
    except ValueError as exc:
        raise ValueError(f"dmp_file {path}: {exc}") from None
    return dmp


def configured_dmp(parameters: dict[str, object]) -> DMP:
    """The DMP a controller runs with these parameters: ``dmp_file`` relearned with any gains.

    Gains not given keep the file's values; ``D = 0`` is critical damping.
    """
    dmp = load_dmp_file(resolve_dmp_file(str(parameters.get("dmp_file", ""))))
    gains = {**gains_of(dmp), **{k: v for k, v in parameters.items() if k in DMP_PARAMETERS}}
    return relearn(dmp, gains)


def check_offset(value: object, name: str = EXCHANGE_OFFSET_KEY) -> np.ndarray:
    """``value`` as an exchange offset: 3 finite numbers (m), under 1 m long.

    Raises
    ------
    ValueError
        Not 3 finite numbers, or longer than 1 m (no handover has the hands a metre apart).
    """
    try:
        offset = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected 3 numbers [dx, dy, dz] in m, got {value!r}") from None
    if offset.shape != (3,) or not np.all(np.isfinite(offset)):
        raise ValueError(f"{name}: expected 3 finite numbers [dx, dy, dz] in m, got {value!r}")
    if float(np.linalg.norm(offset)) > 1.0:
        raise ValueError(f"{name}: {offset.tolist()} is longer than 1 m")
    return offset


def exchange_offset_of(dmp: DMP) -> np.ndarray:
    """The exchange offset a DMP file carries: the taker's hand minus the giver's at the
    exchange, m, in the DMP's frame (``lwr_base``); zeros when it carries none (the paper's
    goal: the hand itself)."""
    value = (dmp.metadata or {}).get(EXCHANGE_OFFSET_KEY)
    return np.zeros(3) if value is None else check_offset(value, f"metadata {EXCHANGE_OFFSET_KEY}")
