"""The variants of the experiment, written once: the DMP formulations and the baselines.

``evaluate``, ``report`` and the figures take their lists from here. The DMP formulations are
the core's (:data:`dmp_handover.dmp.formulations.FORMULATIONS`: ``original`` eq 1-4, ``bio``
eq 5, ``decoupled`` eq 7-10, run with kv = 0), plus ``decoupled_kv`` (the decoupled DMP with the
goal-velocity term of eq 11), the controller's options beyond the paper on ``decoupled_kv``
(:data:`OPTION_VARIANTS`: ``goal_model`` and ``timing``, :mod:`dmp_handover.control.goal_model`)
and the baseline ``replay`` (the demonstration's path shifted to the new start, no DMP: what
every number is compared with).
"""

from __future__ import annotations

from dmp_handover.dmp.formulations import FORMULATIONS as _CORE

#: The decoupled DMP with the goal-velocity term (eq 11).
WITH_GOAL_VELOCITY = "decoupled_kv"

#: The baseline without a DMP: the demonstration replayed from the new start.
REPLAY = "replay"

#: Every DMP variant, in the order of the tables: the core's formulations, then eq 11.
DMP_VARIANTS: tuple[str, ...] = (*_CORE, WITH_GOAL_VELOCITY)

#: ``decoupled_kv`` with the controller's options beyond the paper: variant ->
#: ``(goal_model, timing)`` (the paper's ``decoupled_kv`` is ``("observed", "fixed")``).
OPTIONS: dict[str, tuple[str, str]] = {
    "predicted": ("predicted", "fixed"),
    "coupled": ("observed", "coupled"),
    "predicted_coupled": ("predicted", "coupled"),
}

#: The option variants, in the order of the tables.
OPTION_VARIANTS: tuple[str, ...] = tuple(OPTIONS)

#: Variants that are not DMPs.
BASELINES: tuple[str, ...] = (REPLAY,)

#: Every variant of the experiment, in the order of the tables.
VARIANTS: tuple[str, ...] = (*DMP_VARIANTS, *OPTION_VARIANTS, *BASELINES)


def options_of(variant: str) -> tuple[str, str]:
    """``(goal_model, timing)`` of a DMP variant: the paper's ``("observed", "fixed")`` for the
    formulations, :data:`OPTIONS` for the others."""
    return OPTIONS.get(variant, ("observed", "fixed"))


def formulation_of(variant: str) -> str:
    """The core formulation a DMP variant runs (``decoupled_kv`` -> ``decoupled``).

    Raises
    ------
    ValueError
        For a variant that is not a DMP.
    """
    if variant == WITH_GOAL_VELOCITY or variant in OPTIONS:
        return "decoupled"
    if variant in _CORE:
        return variant
    raise ValueError(f"variant: expected one of {DMP_VARIANTS}, got {variant!r}")
