r"""Where the robot reaches and when: the controller's goal model and timing options.

Two options of :class:`~dmp_handover.control.HandoverController` (and of ``evaluate``,
``learn`` and ``dmp_node``), each with the paper's behaviour as one choice:

``goal_model``
    ``observed`` (the paper): the goal is the partner's hand as observed now, plus the exchange
    offset (eq 7-11 driven by :math:`g(t)`). ``predicted``: the goal is the end point of the
    partner's reach predicted from the hand observed so far
    (:class:`~dmp_handover.perception.reach_prediction.ReachPredictor`, a causal fit of a
    human reach model), blended with the observed hand by the prediction's confidence (the
    observed hand when the prediction is unreliable: at rest, early, a corrected reach), plus
    the exchange offset.
``timing``
    ``fixed`` (the paper): the DMP runs at its demonstration's tau. ``coupled``: tau is adapted
    online (:class:`~dmp_handover.dmp.timing.TimingCoupler`, within bounds that keep the rest
    of the motion within the robot's speed and acceleration) so that the DMP arrives when the
    partner's reach is predicted to end, plus the exchange lag learned from the demonstration
    (the exchange time minus the giver's predicted arrival).

:class:`GoalModel` turns each observed hand sample into a :class:`GoalEstimate` (goal, its
uncertainty, the predicted arrival); it refits only when a sample arrives (the perception
rate, 30 Hz), never in the control cycle. The controller's ``ArrivalHistory`` holds the predicted
arrivals (:class:`~dmp_handover.control.motion_clock.ArrivalHistory`) with the zero-order hold
of the goals, so the coupled motion uses nothing observed after a grid time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from dmp_handover.perception.reach_prediction import ReachPredictor, ReachPredictorConfig

#: The choices of ``goal_model``: the paper's first.
GOAL_MODELS = ("observed", "predicted")
#: The choices of ``timing``: the paper's first.
TIMINGS = ("fixed", "coupled")
#: Keys of the options and of the learned coupling quantities in a DMP file's metadata.
GOAL_MODEL_KEY = "goal_model"
TIMING_KEY = "timing"
EXCHANGE_LAG_KEY = "exchange_lag_s"
#: Largest |exchange lag| accepted (s): a taker takes the object within a second of the
#: giver's hand arriving, not later.
MAX_EXCHANGE_LAG_S = 1.0


def check_option(name: str, value: object) -> str:
    """``value`` as a choice of ``goal_model`` or ``timing`` (ValueError naming it otherwise)."""
    choices = {GOAL_MODEL_KEY: GOAL_MODELS, TIMING_KEY: TIMINGS}[name]
    if value not in choices:
        raise ValueError(f"{name}: expected one of {', '.join(choices)}, got {value!r}")
    return str(value)


def check_exchange_lag(value: object, name: str = EXCHANGE_LAG_KEY) -> float:
    """``value`` as an exchange lag: a finite number of seconds within
    :data:`MAX_EXCHANGE_LAG_S` (ValueError naming ``name`` otherwise)."""
    try:
        lag = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a number of seconds, got {value!r}") from None
    if not (math.isfinite(lag) and abs(lag) <= MAX_EXCHANGE_LAG_S):
        raise ValueError(f"{name}: expected seconds within +-{MAX_EXCHANGE_LAG_S:g}, "
                         f"got {value!r}")  # fmt: skip
    return lag


def exchange_lag_of(metadata: dict | None) -> float:
    """The exchange lag a DMP file's metadata carries (s; 0 when absent)."""
    value = (metadata or {}).get(EXCHANGE_LAG_KEY)
    return 0.0 if value is None else check_exchange_lag(value, f"metadata {EXCHANGE_LAG_KEY}")


class GoalEstimate(NamedTuple):
    """The goal model's output after one hand sample.

    Attributes
    ----------
    time : float
        The sample's time (s).
    point : ndarray, shape (d,)
        Where the partner's hand will be at the exchange (m): the observed hand
        (``observed``), or the predicted end point of its reach blended with the observed hand
        by the confidence (``predicted``). The DMP's goal is this plus the exchange offset.
    std : ndarray, shape (d,)
        Its standard deviation per axis (m): 0 for ``observed`` (the observation's own noise
        aside), the prediction's posterior spread times the confidence for ``predicted``.
    arrival_time : float
        When the robot should arrive (s): the partner's predicted arrival plus the exchange
        lag; nan without a reliable prediction (always nan when no predictor runs).
    confidence : float
        Weight of the prediction in ``point``, [0, 1] (0 for ``observed``).
    """

    time: float
    point: np.ndarray
    std: np.ndarray
    arrival_time: float
    confidence: float


@dataclass(frozen=True)
class GoalModelConfig:
    """The options of :class:`GoalModel`.

    ``kind``: :data:`GOAL_MODELS`. ``predict_arrival`` runs the predictor for the arrival time
    even with ``kind`` = ``observed`` (the ``coupled`` timing needs it). ``exchange_lag_s``:
    the exchange time minus the giver's predicted arrival in the demonstration (s).
    """

    kind: str = "observed"
    predict_arrival: bool = False
    exchange_lag_s: float = 0.0
    predictor: ReachPredictorConfig | None = None

    def __post_init__(self) -> None:
        check_option(GOAL_MODEL_KEY, self.kind)
        object.__setattr__(self, "exchange_lag_s", check_exchange_lag(self.exchange_lag_s))

    @property
    def uses_predictor(self) -> bool:
        """Whether :class:`GoalModel` runs a reach predictor."""
        return self.kind == "predicted" or self.predict_arrival


class GoalModel:
    """Where the partner's hand will be at the exchange, one observed sample at a time (causal:
    each output depends on that sample and earlier ones only).

    Parameters
    ----------
    n_dims : int
        Dimension of the hand (3).
    config : GoalModelConfig, optional

    Examples
    --------
    Each hand sample (the perception rate), not each control cycle::

        estimate = model.update(stamp, hand)
        goal = estimate.point + exchange_offset      # the goal g of eq 7-11
    """

    def __init__(self, n_dims: int = 3, config: GoalModelConfig | None = None) -> None:
        self.config = config or GoalModelConfig()
        self.n_dims = int(n_dims)
        self._predictor = (ReachPredictor(self.n_dims, self.config.predictor)
                           if self.config.uses_predictor else None)  # fmt: skip
        self._zero = np.zeros(self.n_dims)

    @property
    def predictor(self) -> ReachPredictor | None:
        """The reach predictor (None when neither option needs it)."""
        return self._predictor

    def reset(self) -> None:
        """Forget every sample (a new partner, time running back)."""
        if self._predictor is not None:
            self._predictor.reset()

    def update(self, t: float, hand: ArrayLike) -> GoalEstimate:
        """The estimate after the hand sample ``hand`` (m) observed at ``t`` (s).

        Raises
        ------
        ValueError
            ``t`` not finite or ``hand`` not ``n_dims`` finite numbers (from the predictor).
        """
        hand = np.asarray(hand, dtype=float).reshape(-1)
        if self._predictor is None:
            return GoalEstimate(float(t), hand, self._zero, math.nan, 0.0)
        estimate = self._predictor.update(t, hand)
        arrival = (estimate.arrival_time + self.config.exchange_lag_s
                   if estimate.reliable else math.nan)  # fmt: skip
        if self.config.kind == "observed":
            return GoalEstimate(float(t), hand, self._zero, arrival, 0.0)
        std = estimate.confidence * np.where(np.isfinite(estimate.endpoint_std),
                                             estimate.endpoint_std, 0.0)  # fmt: skip
        return GoalEstimate(float(t), estimate.goal, std, arrival, float(estimate.confidence))

    def update_many(self, t: ArrayLike, hands: ArrayLike) -> list[GoalEstimate]:
        """:meth:`update` of each sample in order (a recording known in advance)."""
        times = np.asarray(t, dtype=float).tolist()
        return [self.update(ti, h) for ti, h in zip(times, np.asarray(hands, dtype=float),
                                                    strict=True)]  # fmt: skip
