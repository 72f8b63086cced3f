"""The parameters of a DMP checked: formulation, basis size, gains, phase decay and the goal
weighting of eq 9 (shared by :mod:`dmp_handover.dmp.model` and :mod:`dmp_handover.dmp.io`)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dmp_handover.dmp.formulations import FORMULATIONS

Array = NDArray[np.float64]
FORMULATION_NAMES = tuple(FORMULATIONS)
#: Ranges of the parameters: outside them the phase, the basis or the RK4 substeps stop being
#: representable in double precision (alpha), or the dynamics are not a DMP any more.
ALPHA_RANGE = (1e-3, 50.0)
GAIN_MAX = 1e6
N_BASIS_MAX = 10_000


def _positive(name: str, value: Any) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not (number > 0.0 and math.isfinite(number)):
        raise ValueError(f"{name} must be positive and finite, got {value!r}")
    return number


def _in_range(name: str, value: Any, low: float, high: float) -> float:
    number = _positive(name, value)
    if not low <= number <= high:
        raise ValueError(f"{name} must be in [{low:g}, {high:g}], got {value!r}")
    return number


def _per_dimension(name: str, value: Any, n_dims: int, positive: bool) -> Array:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number or {n_dims} numbers, got {value!r}") from None
    if arr.ndim == 0:
        arr = np.full(n_dims, float(arr))
    if arr.shape != (n_dims,):
        raise ValueError(f"{name} must be a scalar or have length {n_dims}, got shape "
                         f"{arr.shape}")
    if not np.all(np.isfinite(arr)) or (positive and not np.all(arr > 0)):
        kind = "positive and finite" if positive else "finite"
        raise ValueError(f"{name} must be {kind}, got {arr.tolist()}")
    return arr


def check_parameters(
    formulation: str, n_basis: Any, K: Any, D: Any, alpha: Any, mu: Any, sigma: Any, kv: Any,
    n_dims: int,
) -> dict[str, Any]:
    """The DMP parameters validated and normalised (``D=None``: critical damping, ``2 sqrt(K)``;
    ``mu``, ``sigma``: one value per dimension); ValueError naming the first bad one."""
    if formulation not in FORMULATIONS:
        raise ValueError(f"formulation must be one of {FORMULATION_NAMES}, got {formulation!r}")
    if (
        isinstance(n_basis, bool) or not isinstance(n_basis, int | np.integer)
        or not 1 <= n_basis <= N_BASIS_MAX
    ):
        raise ValueError(f"n_basis must be an integer in [1, {N_BASIS_MAX}], got {n_basis!r}")
    stiffness = _positive("K", K)
    if stiffness > GAIN_MAX:
        raise ValueError(f"K must be at most {GAIN_MAX:g}, got {K!r}")
    if D is None:
        damping = 2.0 * math.sqrt(stiffness)
    else:
        try:
            damping = float(D)
        except (TypeError, ValueError):
            raise ValueError(f"D must be a number or None, got {D!r}") from None
        if not 0.0 <= damping <= GAIN_MAX:
            raise ValueError(f"D must be in [0, {GAIN_MAX:g}], got {D!r}")
    try:
        velocity_gain = float(kv)
    except (TypeError, ValueError):
        raise ValueError(f"kv must be a number, got {kv!r}") from None
    if not abs(velocity_gain) <= GAIN_MAX:
        raise ValueError(f"kv must be finite, at most {GAIN_MAX:g} in magnitude, got {kv!r}")
    if velocity_gain != 0.0 and formulation != "decoupled":
        raise ValueError(f"kv (eq 11) is used by the decoupled formulation only, got kv={kv!r} "
                         f"with formulation={formulation!r}")
    return {
        "formulation": formulation,
        "n_basis": int(n_basis),
        "K": stiffness,
        "D": damping,
        "alpha": _in_range("alpha", alpha, *ALPHA_RANGE),
        "mu": _per_dimension("mu", mu, n_dims, positive=False),
        "sigma": _per_dimension("sigma", sigma, n_dims, positive=True),
        "kv": velocity_gain,
    }
