"""Segmenting a recorded handover: the taker's reach onset, the exchange, the end of the approach.

Rules that survive real motion capture (the KTH recordings) as well as the synthetic ones:

- **Held frames**: a sample that repeats the previous one exactly (a frame the tracker held,
  about 1 in 10 in the KTH raw files) is not a measurement: it is removed before any speed
  is estimated (:func:`drop_held_samples`), otherwise it reads as a zero velocity.
- **Reach onset** (:func:`detect_reach_onset`): speeds by the least-squares window of
  :mod:`~dmp_handover.perception.onset` (0.1 s), runs at or above 0.05 m/s; the reach is the
  run that holds the peak speed before the exchange, and its onset is the start of that run.
  Fidgeting before the reach (a short motion, then stillness) forms earlier runs and is
  skipped; motion that never stops before the file's start (a taker already moving: half of
  the processed KTH files) makes the run start at the first estimate, and the onset is the
  first sample, flagged ``already_moving``. On a recording whose only motion is the reach
  (the synthetic ones) this is exactly :func:`~dmp_handover.perception.detect_onset`.
- **Exchange**, when the recording has no grip forces (its ``/experiment/info`` has no
  ``exchange_time``): the first time the hands come within :data:`EXCHANGE_TOLERANCE_M` of
  their closest approach (``dmp_handover.experiment.metrics.closest_approach_time`` with that
  tolerance). Real hands hold the two ends of the object and stay about as close during the
  transfer, so the minimum itself may fall anywhere in that plateau; its first entry is when
  they met.
- **End of the approach** (:func:`approach_end`): the first time after the reach's peak that
  the speed falls below the onset threshold (the hand has arrived), at the latest the last
  sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dmp_handover.perception.onset import (
    DEFAULT_DURATION_S,
    DEFAULT_MAX_GAP_S,
    DEFAULT_SPEED_THRESHOLD_MPS,
    DEFAULT_WINDOW_S,
    TIME_TOLERANCE_S,
    OnsetDetector,
    _runs,
    _speed_estimates,
)

#: The hands have met once their distance is within this of its minimum (m). On the three raw
#: KTH handovers this rule gives 3.19, 3.24, 3.17 s against the grip-force exchange at 3.20,
#: 3.32, 3.30 s (1 cm: 0.03-0.2 s early; the minimum itself: at the giver's release).
EXCHANGE_TOLERANCE_M = 0.005

__all__ = [
    "EXCHANGE_TOLERANCE_M",
    "ReachOnset",
    "approach_end",
    "detect_reach_onset",
    "drop_held_samples",
]


def drop_held_samples(t: ArrayLike, positions: ArrayLike) -> tuple[NDArray, NDArray]:
    """The samples that are not exact repeats of the previous one (held tracker frames).

    Parameters
    ----------
    t : array_like, shape (N,)
    positions : array_like, shape (N, d)

    Returns
    -------
    t, positions
        The first sample and every sample that differs from its predecessor.
    """
    times = np.asarray(t, dtype=float)
    points = np.asarray(positions, dtype=float).reshape(times.shape[0], -1)
    keep = np.concatenate([[True], np.any(points[1:] != points[:-1], axis=1)])
    return times[keep], points[keep]


@dataclass(frozen=True)
class ReachOnset:
    """The onset of the main reach of a recorded hand.

    Attributes
    ----------
    time : float
        Onset (s, the samples' clock).
    already_moving : bool
        The hand was moving from the first estimate on: ``time`` is the first sample.
    peak_time : float
        Time of the reach's peak speed (s).
    peak_speed : float
        That speed (m/s; along ``direction`` if given).
    """

    time: float
    already_moving: bool
    peak_time: float
    peak_speed: float


def _estimates(t: ArrayLike, positions: ArrayLike, detector: OnsetDetector):
    times, points = drop_held_samples(t, positions)
    if np.any(np.diff(times) <= 0.0) or not np.all(np.isfinite(points)):
        raise ValueError("t, positions: expected finite samples at strictly increasing times")
    if times.size < 2:  # a point that never moves
        return None, times
    return _speed_estimates(times, points, detector), times


def detect_reach_onset(
    t: ArrayLike,
    positions: ArrayLike,
    *,
    before: float | None = None,
    direction: ArrayLike | None = None,
    speed_threshold_mps: float = DEFAULT_SPEED_THRESHOLD_MPS,
    duration_s: float = DEFAULT_DURATION_S,
    window_s: float = DEFAULT_WINDOW_S,
    max_gap_s: float = DEFAULT_MAX_GAP_S,
) -> ReachOnset | None:
    """The onset of the reach that holds the peak speed (the rule of the module docstring).

    Parameters
    ----------
    t : array_like, shape (N,)
        Strictly increasing sample times (s).
    positions : array_like, shape (N, d)
        Positions (m).
    before : float, optional
        Only speeds estimated at or before this time count for the peak (the exchange).
    direction, speed_threshold_mps, duration_s, window_s, max_gap_s
        As for :class:`~dmp_handover.perception.OnsetDetector`.

    Returns
    -------
    ReachOnset or None
        None if no run of motion lasts ``duration_s``.

    Raises
    ------
    ValueError
        Samples not finite or times not increasing, or a parameter out of range.
    """
    detector = OnsetDetector(speed_threshold_mps, duration_s, direction, window_s, max_gap_s)
    estimates, times = _estimates(t, positions, detector)
    if estimates is None:
        return None
    t_mean, speed, segment = estimates
    fast, run_first = _runs(speed, segment, detector.speed_threshold_mps)
    run_length = t_mean - t_mean[np.maximum(run_first, 0)]
    # a run's length is its last estimate's time minus its first's
    continues = np.r_[fast[1:] & (run_first[1:] == run_first[:-1]), False]
    last_of_run = fast & ~continues
    held = run_length >= detector.duration_s - TIME_TOLERANCE_S  # as detect_onset
    lasting = set(run_first[last_of_run & held].tolist())
    if not lasting:
        return None
    window = t_mean <= before if before is not None else np.ones(len(speed), dtype=bool)
    candidates = np.flatnonzero(fast & window & np.isin(run_first, list(lasting)))
    if candidates.size == 0:  # the only lasting motion is after `before`: the earliest one
        first = min(lasting)
        peak = first
    else:
        peak = int(candidates[np.argmax(speed[candidates])])
        first = int(run_first[peak])
    moving = bool(first == 0 and fast[0] and segment[0] == 0)
    return ReachOnset(
        time=float(times[0]) if moving else float(t_mean[first]),
        already_moving=moving,
        peak_time=float(t_mean[peak]),
        peak_speed=float(speed[peak]),
    )


def approach_end(
    t: ArrayLike,
    positions: ArrayLike,
    onset: ReachOnset,
    *,
    speed_threshold_mps: float = DEFAULT_SPEED_THRESHOLD_MPS,
    window_s: float = DEFAULT_WINDOW_S,
    max_gap_s: float = DEFAULT_MAX_GAP_S,
) -> float:
    """The end of the approach: the first time after the reach's peak the speed drops below
    the threshold (the hand has arrived and is nearly still), else the last sample (s)."""
    detector = OnsetDetector(speed_threshold_mps, 0.0, None, window_s, max_gap_s)
    estimates, times = _estimates(t, positions, detector)
    if estimates is None:
        return float(times[-1])
    t_mean, speed, _ = estimates
    slow = np.flatnonzero((t_mean > onset.peak_time) & (speed < speed_threshold_mps))
    return float(t_mean[slow[0]]) if slow.size else float(times[-1])

