"""The DMP parameters of the experiment: :class:`DmpSettings` and their defaults.

The lowest module of the experiment with :mod:`.metrics`, :mod:`.variants` and :mod:`.results`:
:mod:`.learn` learns with these settings, :mod:`.evaluate` drives and sweeps them, and the
figures and the report read them, so none of those needs to import another for them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from dmp_handover.errors import InputError

#: Default number of basis functions of a learned DMP.
DEFAULT_N_BASIS = 50
#: Default decay rate of the canonical system (eq 2).
DEFAULT_ALPHA = 4.0


@dataclass(frozen=True)
class DmpSettings:
    """Parameters of the DMPs of the experiment.

    ``D = 2 * damping_ratio * sqrt(K)`` (1 = critical damping, the library's default) and
    ``kv = kv_over_d * D`` (docs/dmp.md: kv = D removes the steady lag behind a goal moving at
    constant speed once w_g = 1, eq 11).
    """

    K: float = 300.0
    damping_ratio: float = 1.0
    kv_over_d: float = 1.0
    mu: float = 0.7
    sigma: float = 0.05
    alpha: float = DEFAULT_ALPHA
    n_basis: int = DEFAULT_N_BASIS

    def __post_init__(self) -> None:
        for name in ("K", "damping_ratio", "sigma", "alpha"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise InputError(f"{name}: must be a finite value > 0, got {value}")
        if not math.isfinite(self.mu):
            raise InputError(f"mu: must be a finite value, got {self.mu}")
        if not (math.isfinite(self.kv_over_d) and self.kv_over_d >= 0.0):
            raise InputError(f"kv_over_d: must be a finite value >= 0, got {self.kv_over_d}")

    @property
    def D(self) -> float:  # noqa: N802 - the paper's symbol
        """Damping gain."""
        return 2.0 * self.damping_ratio * math.sqrt(self.K)

    @property
    def kv(self) -> float:
        """Gain of the goal-velocity term of eq 11."""
        return self.kv_over_d * self.D


#: The defaults (mu, sigma of the paper; K, damping, kv chosen by the sweep in the report).
DEFAULT_SETTINGS = DmpSettings()
