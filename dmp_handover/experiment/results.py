"""The result rows of the experiment as dataclasses, until ``metrics.json`` is written.

A :class:`Result` is one (recording, variant) row of docs/metrics.md plus the real-data fields;
it reads like the JSON row it becomes (``row["rmse_m"]``, ``"x" in row``, ``dict(row)``) so
that code written against ``metrics.json`` rows takes either, and :meth:`Result.to_json` is
what is written.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, fields
from typing import Any


@dataclass(frozen=True)
class _Row(Mapping):
    """Read access by field name, in field order (the JSON row's keys)."""

    def __getitem__(self, key: str) -> Any:
        if key not in self._names():
            raise KeyError(key)
        return getattr(self, key)

    def __iter__(self) -> Iterator[str]:
        return iter(self._names())

    def __len__(self) -> int:
        return len(self._names())

    @classmethod
    def _names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    def to_json(self) -> dict[str, Any]:
        """The row as written to ``metrics.json`` (lists, floats, None)."""
        return {name: _plain(getattr(self, name)) for name in self._names()}


def _plain(value: Any) -> Any:
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if hasattr(value, "item"):
        return value.item()
    return value


@dataclass(frozen=True, eq=True)
class Scores(_Row):
    """The metrics of one generated path against one recording (see ``evaluate.score``).

    Distances in m, times in s, speeds in m/s. ``final_error_m`` and ``time_to_goal_s`` are
    to the DMP's goal (the observed hand plus the exchange offset); ``final_error_to_partner_m``
    is to the recorded taker's hand at the exchange.
    """

    rmse_m: float
    final_error_m: float
    reversal_m: float
    time_to_goal_s: float | None
    peak_speed_mps: float
    reversal_per_axis_m: list[float]
    partner_peak_speed_mps: float
    partner_time_to_exchange_s: float
    final_error_to_partner_m: float
    peak_speed_ratio: float
    arrival_time_error_s: float | None


@dataclass(frozen=True, eq=True)
class Result(_Row):
    """One row of ``metrics.json``: a recording driven with one variant."""

    bag: str
    formulation: str  # the variant (experiment.variants.VARIANTS)
    rmse_m: float
    final_error_m: float
    reversal_m: float
    time_to_goal_s: float | None
    peak_speed_mps: float
    reversal_per_axis_m: list[float]
    partner_peak_speed_mps: float
    partner_time_to_exchange_s: float
    final_error_to_partner_m: float
    peak_speed_ratio: float
    arrival_time_error_s: float | None
    onset_time_s: float
    exchange_time_s: float
    demo: str | None = None
    design: str | None = None  # "demonstration", "within pair", "across pairs"
    pair: int | None = None
    exchange_offset_m: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])

    @classmethod
    def of(cls, bag: str, formulation: str, scores: Scores, **extra: Any) -> Result:
        """A row from a path's scores and the trial's identification."""
        return cls(bag=bag, formulation=formulation, **dict(scores), **extra)
