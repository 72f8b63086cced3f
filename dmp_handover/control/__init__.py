"""The robot's behaviour without ROS: the handover controller and what it is made of.

- :mod:`~dmp_handover.control.controller`: :class:`HandoverController` (states, input policy,
  start, hold and resume, parameter changes), :class:`Setpoint`, :class:`Event`;
- :mod:`~dmp_handover.control.motion_clock`: the DMP sampled at the clock's time (tick by tick,
  or a whole known goal history at once: :func:`motion_path`, what ``evaluate`` runs);
- :mod:`~dmp_handover.control.goal_model`: the options ``goal_model`` (observed, predicted)
  and ``timing`` (fixed, coupled): :class:`GoalModel` on the reach predictor;
- :mod:`~dmp_handover.control.dmp_config`: the DMP file, its gains, its exchange offset;
- :mod:`~dmp_handover.control.rate`: the rate a loop holds.

It imports the library layers (dmp, kinematics, safety, perception, transforms), never ROS.
"""

from dmp_handover.control.controller import (
    LATE_PERIODS,
    MOTION_PARAMETERS,
    ORIENTATIONS,
    REACHED_DISTANCE_M,
    REACHED_SPEED_MPS,
    RUNTIME_SETTINGS,
    ControllerConfig,
    Event,
    HandoverController,
    HoldPhase,
    Setpoint,
    State,
)
from dmp_handover.control.dmp_config import (
    DMP_PARAMETERS,
    configured_dmp,
    exchange_offset_of,
    formulation_label,
    gains_of,
    load_dmp_file,
    relearn,
    resolve_dmp_file,
)
from dmp_handover.control.goal_model import (
    GOAL_MODELS,
    TIMINGS,
    GoalEstimate,
    GoalModel,
    GoalModelConfig,
)
from dmp_handover.control.motion_clock import (
    ArrivalHistory,
    ClockedMotion,
    Coupling,
    GoalHistory,
    grid_period,
    motion_path,
)
from dmp_handover.control.rate import CpuLedger, RateMonitor

__all__ = [
    "DMP_PARAMETERS",
    "GOAL_MODELS",
    "LATE_PERIODS",
    "MOTION_PARAMETERS",
    "ORIENTATIONS",
    "REACHED_DISTANCE_M",
    "REACHED_SPEED_MPS",
    "RUNTIME_SETTINGS",
    "TIMINGS",
    "ArrivalHistory",
    "ClockedMotion",
    "ControllerConfig",
    "Coupling",
    "CpuLedger",
    "Event",
    "GoalEstimate",
    "GoalHistory",
    "GoalModel",
    "GoalModelConfig",
    "HandoverController",
    "HoldPhase",
    "RateMonitor",
    "Setpoint",
    "State",
    "configured_dmp",
    "exchange_offset_of",
    "formulation_label",
    "gains_of",
    "grid_period",
    "load_dmp_file",
    "motion_path",
    "relearn",
    "resolve_dmp_file",
]
