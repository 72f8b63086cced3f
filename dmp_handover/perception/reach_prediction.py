r"""Where and when the giver's reach will end: a causal fit of a human reach model to the reach.

A human taker does not reach for where the giver's hand is now but for where the exchange will
happen. Point-to-point human reaches follow, to a good approximation, the **minimum-jerk**
profile (Flash and Hogan, "The coordination of arm movements: an experimentally confirmed
mathematical model", J. Neurosci. 5(7), 1985):

.. math::

    x(t) = x_0 + (x_f - x_0)\,m(\tau), \qquad m(\tau) = 10\tau^3 - 15\tau^4 + 6\tau^5,
    \qquad \tau = \operatorname{clip}\left(\frac{t - t_0}{T}, 0, 1\right)

with start time :math:`t_0`, duration :math:`T`, start :math:`x_0` and end point :math:`x_f`;
its speed is the symmetric bell :math:`\lVert x_f - x_0\rVert\,30\tau^2(1-\tau)^2/T` (peak
:math:`1.875\lVert x_f - x_0\rVert/T` at mid-reach). For fixed :math:`(t_0, T)` the profile is
linear in :math:`(x_0, x_f)`, so the fit is a *variable projection*: a grid over
:math:`(t_0, T)` (coarse, then refined three times around the best cells), each cell solved in
closed form (a 2x2 least-squares problem shared by the three axes), its residual sum of squares
:math:`\mathrm{RSS}` scored as a log-posterior

.. math::

    \log p(t_0, T \mid \text{data}) = -\frac{N_{\text{eff}}}{2\sigma^2}
    \frac{\mathrm{RSS}}{N} - \frac{(\ln T - \ln T_{\text{med}})^2}{2 s_T^2} + \text{const}

where :math:`N_{\text{eff}}` counts the samples as independent only once per
``correlation_s`` (model errors are correlated over a reach, not white), :math:`\sigma` is the
larger of ``noise_m`` and the best cell's RMS residual, and the log-normal prior on the
duration is broad. The **estimate** is the end point and the arrival time (when the profile
comes within ``arrival_tolerance_m`` of its end point, the rule of ``arrival_time_error_s``)
of the best cell; its **uncertainty** the posterior spread (standard deviations) of
:math:`x_f` and of the arrival time over the grid: the end point over all durations the
partial reach does not rule out. Early in a reach the spread is large (any duration fits the
first samples); it shrinks past the peak of speed.

Two profiles (``profile``): ``minimum_jerk`` above, and the default ``lognormal``, the
asymmetric bell of the kinematic theory of rapid movements (Plamondon, "A kinematic theory of
rapid human movements", Biol. Cybern. 72, 1995), whose deceleration lasts longer than its
acceleration, as in reaches toward a partner's hand:
:math:`m(t) = \Phi\big((\ln(t - t_0) - \mu)/\sigma\big)`, with
:math:`\mu = \ln T - 2\sigma` (97.7 % of the distance covered at :math:`t_0 + T`) and
:math:`\sigma` a third grid axis (:data:`LOGNORMAL_SIGMAS`). Both are linear in
:math:`(x_0, x_f)`, so the same variable projection fits them. On the KTH handovers the
lognormal profile predicted the end point and the arrival better than minimum jerk from 30 %
of the reach on (``tools/prediction_study.py``); that comparison is the only choice made on
those data.

Fallback to the observed hand
-----------------------------
The :attr:`ReachEstimate.confidence` in [0, 1] blends the predicted end point with the observed
hand (:attr:`ReachEstimate.goal` is ``hand + confidence * (endpoint - hand)``, continuous as the
hand moves), and it is 0 (the observed hand) when

- the hand is at rest (speed below ``rest_speed_mps``) or has not moved for long enough
  (``min_observed_s`` of motion since the onset of the current movement);
- the reach is a second sub-movement in its early part: when the speed falls below
  ``resegment_ratio`` of the movement's peak and rises again (a corrective sub-movement, Meyer
  et al. 1988), the fit restarts from that speed minimum;
- the fit is poor: the posterior spread of the end point exceeds ``max_std_m`` (confidence 1 at
  or below ``good_std_m``, linear in between), or its RMS residual exceeds ``max_rms_m``;
- the predicted end is implausible: a peak speed above ``max_peak_speed_mps``, or an end point
  farther than ``max_lead_m`` from the hand;
- the predicted end time has passed (the reach is over: the hand is where it is).

Defaults are for human arm reaches in general, not tuned on any recorded pair: durations of
point-to-point reaches and handover reaches of 0.2-0.6 m span roughly 0.4-2 s (Flash and
Hogan 1985; Basili et al., "Investigating human-human approach and hand-over", 2009), hence
bounds 0.3-2.5 s and a log-normal prior of median 1 s, log-std 0.5 (a factor 1.65, weak); peak
hand speeds of unhurried reaches are 0.3-1.5 m/s, hence the 2.5 m/s plausibility bound; the arm
reaches at most ~0.8 m (``max_lead_m``). ``noise_m`` is 5 mm (mocap is better; a Kinect hand
is worse, then raise it).

Cost: :meth:`ReachPredictor.update` stores a sample (decimated to ``sample_period_s``) and
refits at most every ``refit_period_s``; between refits it is a few float operations. The refit
is vectorised (about 400 grid cells over at most ``window_s`` of samples).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import ndtr, ndtri

__all__ = ["ReachEstimate", "ReachPredictor", "ReachPredictorConfig", "minimum_jerk"]

Array = NDArray[np.float64]

#: How many of the best cells each refinement of the grid looks around (the fit can be
#: multi-modal early in a reach: a local refinement of the single best cell may miss the mode).
#: Each round halves the cell and evaluates the 27 neighbours of each kept cell in one batch;
#: after the three rounds a cell spans 2.2 % of the duration, 0.9 % of it in start time and
#: 0.02 in the lognormal's sigma, below what 5 mm of noise on a reach resolves. (A
#: Nelder-Mead polish of the best cell, 40 sequential one-cell evaluations, cost three
#: quarters of the refit before; without it the mean error against the exchange point at each
#: tenth of the reach moved by at most 1 mm on 95 KTH handovers, a single estimate's end point
#: by 0.5 mm in the median, 10 mm at the 95th percentile.)
REFINE_AROUND = (4, 2, 1)
#: Seconds of rest before a movement's first moving sample included in its fit.
REST_CONTEXT_S = 0.2

#: Grid of the lognormal profile's log-standard deviation sigma: 0.15-0.6 spans the reported
#: range for reaching and pointing movements (Plamondon 1995; Plamondon et al. 2003).
LOGNORMAL_SIGMAS = (0.15, 0.3, 0.45, 0.6)


def minimum_jerk(tau: ArrayLike) -> Array:
    r"""The minimum-jerk position profile :math:`m(\tau) = 10\tau^3 - 15\tau^4 + 6\tau^5`.

    Flash and Hogan 1985, eq (2); ``tau`` is clipped to [0, 1] (at rest before and after).
    """
    u = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    return u * u * u * (10.0 + u * (-15.0 + 6.0 * u))


@dataclass(frozen=True)
class ReachPredictorConfig:
    """Parameters of :class:`ReachPredictor` (see the module docstring for their sources)."""

    profile: str = "lognormal"
    min_duration_s: float = 0.3
    max_duration_s: float = 2.5
    prior_duration_s: float = 1.0
    prior_log_std: float = 0.5
    noise_m: float = 0.005
    correlation_s: float = 0.05
    rest_speed_mps: float = 0.05
    min_observed_s: float = 0.12
    resegment_ratio: float = 0.5
    good_std_m: float = 0.03
    max_std_m: float = 0.10
    max_rms_m: float = 0.03
    max_peak_speed_mps: float = 2.5
    max_lead_m: float = 0.8
    arrival_tolerance_m: float = 0.02
    sample_period_s: float = 0.02
    refit_period_s: float = 0.04
    window_s: float = 3.0
    speed_window_s: float = 0.1

    def __post_init__(self) -> None:
        if self.profile not in ("lognormal", "minimum_jerk"):
            raise ValueError("ReachPredictorConfig.profile must be 'lognormal' or "
                             f"'minimum_jerk', got {self.profile!r}")
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if name == "profile":
                continue
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0.0):
                raise ValueError(f"ReachPredictorConfig.{name} must be positive and finite, "
                                 f"got {value!r}")
        if not self.min_duration_s < self.max_duration_s:
            raise ValueError("ReachPredictorConfig: min_duration_s must be below max_duration_s")
        if not self.good_std_m < self.max_std_m:
            raise ValueError("ReachPredictorConfig: good_std_m must be below max_std_m")
        if not self.resegment_ratio < 1.0:
            raise ValueError("ReachPredictorConfig.resegment_ratio must be below 1")


class ReachEstimate(NamedTuple):
    """The predictor's output at one time.

    Attributes
    ----------
    time : float
        Time of the latest sample (s).
    hand : ndarray, shape (d,)
        The observed hand (the latest sample).
    endpoint : ndarray, shape (d,)
        Predicted end point of the reach (the observed hand when there is no fit).
    arrival_time : float
        Predicted time the hand comes within ``arrival_tolerance_m`` (2 cm) of the end point
        (s), the rule of ``arrival_time_error_s``; nan when there is no fit.
    endpoint_std : ndarray, shape (d,)
        Posterior standard deviation of the end point per axis (inf without a fit).
    arrival_std : float
        Posterior standard deviation of the end time (s) (inf without a fit).
    start_time, duration : float
        The fitted :math:`t_0` and :math:`T` (nan without a fit).
    confidence : float
        Weight of the prediction in :attr:`goal`, in [0, 1]; 0 is the fallback.
    reason : str
        Why the confidence is what it is: ``"fit"``, ``"rest"``, ``"too early"``,
        ``"uncertain"``, ``"poor fit"``, ``"implausible"``, ``"ended"``.
    """

    time: float
    hand: Array
    endpoint: Array
    arrival_time: float
    endpoint_std: Array
    arrival_std: float
    start_time: float
    duration: float
    confidence: float
    reason: str

    @property
    def goal(self) -> Array:
        """The hand moved toward the predicted end point by the confidence, shape (d,)."""
        if self.confidence == 0.0:
            return self.hand
        return self.hand + self.confidence * (self.endpoint - self.hand)

    @property
    def reliable(self) -> bool:
        """Whether the prediction is used at all (confidence above zero)."""
        return self.confidence > 0.0


class _Fit(NamedTuple):
    endpoint: Array
    arrival_time: float
    endpoint_std: Array
    arrival_std: float
    start_time: float
    duration: float
    rms: float
    peak_speed: float


class ReachPredictor:
    """Causal predictor of the end point and end time of the partner's reach.

    Feed it the hand one sample at a time with :meth:`update`; it returns a
    :class:`ReachEstimate` using nothing after the sample's time (a trajectory cut at time t
    gives the same estimates up to t).

    Parameters
    ----------
    n_dims : int
        Dimension of the hand position (3).
    config : ReachPredictorConfig, optional
        Model bounds, prior, fallback thresholds and rates.

    Examples
    --------
    Each control cycle, with the latest hand sample (``goal_model: predicted``)::

        estimate = predictor.update(now, hand)
        goal = estimate.goal + exchange_offset
    """

    def __init__(self, n_dims: int = 3, config: ReachPredictorConfig | None = None) -> None:
        if isinstance(n_dims, bool) or int(n_dims) != n_dims or n_dims < 1:
            raise ValueError(f"n_dims must be a positive integer, got {n_dims!r}")
        self.n_dims = int(n_dims)
        self.config = config or ReachPredictorConfig()
        self._capacity = math.ceil(self.config.window_s / self.config.sample_period_s) + 2
        self.reset()

    def reset(self) -> None:
        """Forget every sample."""
        self._t = np.empty(2 * self._capacity)
        self._x = np.empty((2 * self._capacity, self.n_dims))
        self._count = 0  # stored samples in _t[_first:_count]
        self._first = 0
        self._last_stored = -math.inf
        self._last_hand: list[float] = []
        self._last_time = -math.inf
        self._last_refit = -math.inf
        inf = np.full(self.n_dims, math.inf)
        # the fit's part of the estimate, (endpoint or None, arrival, std, arrival std, start,
        # duration, confidence, reason): set at each refit
        self._part: tuple = (None, math.nan, inf, math.inf, math.nan, math.nan, 0.0, "rest")
        self._latest: ReachEstimate | None = None
        self._coarse = _CoarseSums()

    @property
    def estimate(self) -> ReachEstimate | None:
        """The latest estimate (None before the first sample)."""
        return self._latest

    def update(self, t: float, position: ArrayLike) -> ReachEstimate:
        """Add the hand at time ``t`` (s); return the estimate at ``t``.

        Samples closer than ``sample_period_s`` to the last stored one, or repeating it exactly
        (a frame the tracker held), update the hand but are not stored for the fit. A time that
        goes back restarts the predictor from this sample.

        Raises
        ------
        ValueError
            ``t`` not finite, or ``position`` not ``n_dims`` finite numbers.
        """
        try:
            hand = np.asarray(position, dtype=float)
            t = float(t)
        except (TypeError, ValueError):
            hand = np.full(0, math.nan)
        if hand.shape != (self.n_dims,) or not math.isfinite(t + float(hand.sum())):
            raise ValueError(
                f"update: expected a finite time and {self.n_dims} finite coordinates, got "
                f"t={t!r}, position={position!r}"
            )
        if t < self._last_time:
            self.reset()
        self._last_time = t
        cfg = self.config
        if t - self._last_stored >= cfg.sample_period_s * 0.999:
            values = hand.tolist()
            if values != self._last_hand:
                self._store(t, hand)
                self._last_hand = values
        if t - self._last_refit >= cfg.refit_period_s * 0.999:
            self._last_refit = t
            self._part = self._refit(hand)
        endpoint, arrival, std, arrival_std, start, duration, confidence, reason = self._part
        if endpoint is None:
            endpoint = hand
        elif t >= arrival and confidence > 0.0:
            confidence, reason = 0.0, "ended"
        self._latest = ReachEstimate(t, hand, endpoint, arrival, std, arrival_std, start,
                                     duration, confidence, reason)
        return self._latest

    # -- storage ---------------------------------------------------------------------------
    def _store(self, t: float, hand: Array) -> None:
        if self._count == len(self._t):  # compact: keep the last window
            keep = self._capacity
            start = self._count - keep
            self._t[:keep] = self._t[start : self._count]
            self._x[:keep] = self._x[start : self._count]
            self._first = max(0, self._first - start)
            self._count = keep
        self._t[self._count] = t
        self._x[self._count] = hand
        self._count += 1
        self._last_stored = t
        while self._t[self._first] < t - self.config.window_s:
            self._first += 1

    # -- fitting ---------------------------------------------------------------------------
    def _refit(self, hand: Array) -> tuple:
        cfg = self.config
        inf = np.full(self.n_dims, math.inf)
        t = self._t[self._first : self._count]
        x = self._x[self._first : self._count]

        def fallback(reason: str) -> tuple:
            return (None, math.nan, inf, math.inf, math.nan, math.nan, 0.0, reason)

        if len(t) < 4:
            return fallback("too early")
        speed = _speeds(t, x, cfg.speed_window_s)
        if speed[-1] < cfg.rest_speed_mps:
            return fallback("rest")
        start = _movement_start(speed, cfg.rest_speed_mps, cfg.resegment_ratio)
        if t[-1] - t[start] < cfg.min_observed_s:
            return fallback("too early")
        # moving at the first stored sample: the reach began before it (t0 well before)
        # the samples at rest just before the movement are data too: they pin its start
        before = int(np.searchsorted(t, t[start] - REST_CONTEXT_S, side="left"))
        fit = _fit_reach(t[before:], x[before:], float(t[start]), cfg, self._coarse)
        spread = float(np.linalg.norm(fit.endpoint_std))
        confidence = min(1.0, max(0.0, (cfg.max_std_m - spread)
                                  / (cfg.max_std_m - cfg.good_std_m)))
        # inverse-variance weighting of the two estimates of the end point: the hand, off by
        # the remaining distance r, and the fit, off by its spread
        remaining2 = float(np.sum((fit.endpoint - hand) ** 2))
        confidence *= remaining2 / (remaining2 + spread * spread) if remaining2 > 0.0 else 0.0
        reason = "fit" if confidence > 0.0 else "uncertain"
        if fit.rms > cfg.max_rms_m:
            confidence, reason = 0.0, "poor fit"
        elif (
            fit.peak_speed > cfg.max_peak_speed_mps
            or float(np.linalg.norm(fit.endpoint - hand)) > cfg.max_lead_m
        ):
            confidence, reason = 0.0, "implausible"
        return (fit.endpoint, fit.arrival_time, fit.endpoint_std, fit.arrival_std,
                fit.start_time, fit.duration, confidence, reason)


def _speeds(t: Array, x: Array, window: float) -> Array:
    """Speed at each sample: the least-squares slope through the samples of the preceding
    ``window`` seconds (causal; the rule of :mod:`~dmp_handover.perception.onset`, whose
    noise is about 10 sigma per second per axis at 100 Hz over 0.1 s)."""
    tc = t - t[0]
    zero = np.zeros((1,))
    c1 = np.concatenate([zero, np.cumsum(tc)])
    c2 = np.concatenate([zero, np.cumsum(tc * tc)])
    cx = np.concatenate([np.zeros((1, x.shape[1])), np.cumsum(x, axis=0)])
    ctx = np.concatenate([np.zeros((1, x.shape[1])), np.cumsum(tc[:, None] * x, axis=0)])
    end = np.arange(1, len(t) + 1)
    begin = np.minimum(np.searchsorted(tc, tc - window, side="left"), end - 2)
    begin = np.maximum(begin, 0)
    n = (end - begin).astype(float)
    st = c1[end] - c1[begin]
    stt = c2[end] - c2[begin]
    sx = cx[end] - cx[begin]
    stx = ctx[end] - ctx[begin]
    det = n * stt - st * st
    slope = (n[:, None] * stx - st[:, None] * sx) / np.where(det > 0.0, det, np.inf)[:, None]
    return np.sqrt(np.sum(slope * slope, axis=1))


def _movement_start(speed: Array, rest: float, ratio: float) -> int:
    """Index where the current movement (or its latest sub-movement) starts.

    After the last sample at rest (speed below ``rest``), the latest local speed minimum below
    ``ratio`` of the peak before it that is followed by a rise above ``minimum / ratio`` (a
    corrective sub-movement; the hysteresis keeps noise on a plateau from splitting a reach).
    """
    below = np.flatnonzero(speed < rest)
    start = int(below[-1]) + 1 if len(below) else 0
    peak = 0.0
    low_index = -1
    low = math.inf
    for k in range(start, len(speed)):
        value = float(speed[k])
        if low_index < 0:
            peak = max(peak, value)
            if value < ratio * peak:
                low_index, low = k, value
        elif value < low:
            low_index, low = k, value
        elif value > low / ratio:
            start, peak, low_index, low = low_index, value, -1, math.inf
    return start


def _profile(rel: Array, t0: Array, duration: Array, shape: Array, kind: str) -> Array:
    """Normalised position profiles (G, n) of the grid cells at times ``rel`` (n,)."""
    since = rel[None, :] - t0[:, None]
    if kind == "minimum_jerk":
        return minimum_jerk(since / duration[:, None])
    # lognormal speed (Plamondon 1995): x = x0 + (xf - x0) Phi((ln(t - t0) - mu) / sigma),
    # mu = ln(duration) - 2 sigma (97.7 % of the distance at t0 + duration)
    sigma = shape[:, None]
    log_since = np.log(np.maximum(since, 1e-9))
    z = (log_since - np.log(duration)[:, None]) / sigma + 2.0
    return np.where(since > 0.0, ndtr(z), 0.0)


def _peak_speed(amplitude: Array, duration: Array, shape: Array, kind: str) -> Array:
    """Peak speed of each cell's profile for the amplitude ``|xf - x0|``."""
    if kind == "minimum_jerk":
        return 1.875 * amplitude / duration
    median = duration * np.exp(-2.0 * shape)
    return amplitude * np.exp(0.5 * shape * shape) / (shape * math.sqrt(2.0 * math.pi) * median)


_MJ_TAU = np.linspace(0.0, 1.0, 2001)
_MJ_POSITION = minimum_jerk(_MJ_TAU)


def _arrival_fraction(remaining: Array, duration: Array, shape: Array, kind: str) -> Array:
    """Time after t0 (s) at which a profile has ``remaining`` (fraction of its amplitude) left."""
    if kind == "minimum_jerk":
        return duration * np.interp(1.0 - remaining, _MJ_POSITION, _MJ_TAU)
    # Phi(z) = 1 - remaining: ln(t - t0) = ln(duration) + sigma (z - 2)
    return duration * np.exp(shape * (ndtri(1.0 - remaining) - 2.0))


class _CoarseSums:
    """The coarse grid's sums over the samples of the current movement, kept between refits.

    A refit adds the samples stored since the last one: the sums of the profile (``s1``), its
    square (``s2``) and its product with the hand (``sy``) over the samples of the fit, for
    every coarse cell. They depend on the samples and the movement's first moving sample only
    (the profile is a function of the time since it), so while that and the fit's first sample
    stay, only the new samples' columns are computed: the coarse grid was most of a refit's
    cost. A new movement start or a window that dropped samples starts the sums again.
    """

    def __init__(self) -> None:
        self.key: tuple[float, float] | None = None  # (t_first, time of the fit's first sample)
        self.count = 0  # samples summed
        self.s1 = self.s2 = self.sy = np.empty(0)


@functools.lru_cache(maxsize=4)
def _coarse_grid(kind: str, min_duration_s: float, max_duration_s: float) -> tuple[Array, ...]:
    """The coarse grid's cells (3, G), its cell size, lower and upper bounds per axis, and the
    27 neighbour offsets of a refinement (read-only arrays, shared by every fit)."""
    log_tmin, log_tmax = math.log(min_duration_s), math.log(max_duration_s)
    # t0 = t_first - a T, t_first the first moving sample: a reach seen from its start (a
    # ~ 0.05-0.3: the speed crosses the rest threshold after t0) or already under way at the
    # first sample (a up to 0.6); the rest samples before t_first, when there are any, rule out
    # the starts they contradict
    a_max = 0.6
    log_t = np.linspace(log_tmin, log_tmax, 13)
    a = np.linspace(-0.05, a_max, 10)
    shapes = np.array([1.0]) if kind == "minimum_jerk" else np.array(LOGNORMAL_SIGMAS)
    steps = np.array([log_t[1] - log_t[0], a[1] - a[0],
                      shapes[1] - shapes[0] if len(shapes) > 1 else 0.0])
    lows = np.array([log_tmin, -0.05, shapes[0]])
    highs = np.array([log_tmax, a_max, shapes[-1]])
    grid = np.stack([g.ravel() for g in np.meshgrid(log_t, a, shapes, indexing="ij")])
    offsets = np.stack([g.ravel() for g in np.meshgrid(*([np.arange(-1.0, 2.0)] * 3),
                                                        indexing="ij")])
    for array in (grid, steps, lows, highs, offsets):
        array.flags.writeable = False
    return grid, steps, lows, highs, offsets


def _fit_reach(
    t: Array, x: Array, t_first: float, cfg: ReachPredictorConfig,
    coarse_sums: _CoarseSums | None = None,
) -> _Fit:
    """Variable-projection fit of the reach profile (module docstring); ``coarse_sums`` keeps
    the coarse grid's sums from the last fit of the same movement (:class:`_CoarseSums`)."""
    kind = cfg.profile
    rel = t - t_first
    n = len(t)
    grid, steps, lows, highs, offsets = _coarse_grid(kind, cfg.min_duration_s,
                                                     cfg.max_duration_s)  # fmt: skip
    y_sum = x.sum(axis=0)
    yy = float(np.sum(x * x))
    eff = max(1.0, (t[-1] - t[0]) / cfg.correlation_s)
    sigma2_floor = x.shape[1] * cfg.noise_m**2

    def sums(cells: Array, duration: Array, k: int) -> tuple[Array, Array, Array]:
        """The sums of the cells' profiles over the samples from ``k`` on."""
        m = _profile(rel[k:], -cells[1] * duration, duration, cells[2], kind)  # (G, n - k)
        return m.sum(axis=1), np.einsum("gi,gi->g", m, m), m @ x[k:]

    def evaluate(cells: Array, summed: tuple[Array, Array, Array] | None = None
                 ) -> tuple[Array, Array, Array]:  # fmt: skip
        duration = np.exp(cells[0])
        s1, s2, sy = sums(cells, duration, 0) if summed is None else summed
        det = n * s2 - s1 * s1
        ok = det > 1e-9 * n * n
        det = np.where(ok, det, 1.0)
        # x = a + b m: a = x0, a + b = xf (normal equations, shared by the axes)
        b = (n * sy - s1[:, None] * y_sum[None, :]) / det[:, None]
        a0 = (y_sum[None, :] - b * s1[:, None]) / n
        rss = yy - np.sum(a0 * y_sum[None, :] + b * sy, axis=1)
        # hard bounds of a human reach: its amplitude and its peak speed (module docstring)
        amplitude = np.sqrt(np.sum(b * b, axis=1))
        ok &= (amplitude <= cfg.max_lead_m) & (
            _peak_speed(amplitude, duration, cells[2], kind) <= cfg.max_peak_speed_mps
        )
        rss = np.where(ok, np.maximum(rss, 0.0), np.inf)
        return rss, a0, b

    summed = None
    if coarse_sums is not None:
        key = (float(t_first), float(t[0]))
        if coarse_sums.key != key or coarse_sums.count > n:
            coarse_sums.key, coarse_sums.count = key, 0
            zeros = np.zeros(grid.shape[1])
            coarse_sums.s1, coarse_sums.s2 = zeros, zeros.copy()
            coarse_sums.sy = np.zeros((grid.shape[1], x.shape[1]))
        if coarse_sums.count < n:
            s1, s2, sy = sums(grid, np.exp(grid[0]), coarse_sums.count)
            coarse_sums.s1 = coarse_sums.s1 + s1
            coarse_sums.s2 = coarse_sums.s2 + s2
            coarse_sums.sy = coarse_sums.sy + sy
            coarse_sums.count = n
        summed = (coarse_sums.s1, coarse_sums.s2, coarse_sums.sy)
    cells = grid
    rss, a0, b = evaluate(cells, summed)
    coarse = len(rss)
    all_cells, all_rss, all_a0, all_b = [cells], [rss], [a0], [b]
    for keep in REFINE_AROUND:  # refine around the best cells (log-prior included)
        sigma2 = max(sigma2_floor, float(np.min(rss)) / n)
        score = _log_posterior(rss, cells[0], cfg, eff, n, sigma2)
        best = cells[:, np.argsort(score)[-keep:]]  # (3, keep)
        steps = steps / 2.0
        cells = (best[:, :, None] + steps[:, None, None] * offsets[:, None, :]).reshape(3, -1)
        cells = np.clip(cells, lows[:, None], highs[:, None])
        rss, a0, b = evaluate(cells)
        all_cells.append(cells)
        all_rss.append(rss)
        all_a0.append(a0)
        all_b.append(b)
    cells = np.concatenate(all_cells, axis=1)
    rss = np.concatenate(all_rss)
    a0 = np.concatenate(all_a0)
    b = np.concatenate(all_b)
    duration = np.exp(cells[0])
    rms2 = float(np.min(rss)) / n
    score = _log_posterior(rss, cells[0], cfg, eff, n, max(sigma2_floor, rms2))
    best = int(np.argmax(score))
    endpoints = a0 + b
    # arrival: when the profile comes within the tolerance of its end point (the rule of
    # arrival_time_error_s), not its asymptote
    remaining = np.clip(cfg.arrival_tolerance_m / np.maximum(np.linalg.norm(b, axis=1), 1e-9),
                        1e-6, 1.0)
    ends = t_first - cells[1] * duration + _arrival_fraction(remaining, duration, cells[2], kind)
    # posterior over the coarse grid only (the refinements are denser: they would count twice)
    w = np.exp(score[:coarse] - np.max(score[:coarse]))
    w /= w.sum()
    mean_end = w @ endpoints[:coarse]
    end_std = np.sqrt(np.maximum(w @ (endpoints[:coarse] - mean_end) ** 2, 0.0))
    mean_t = float(w @ ends[:coarse])
    t_std = math.sqrt(max(float(w @ (ends[:coarse] - mean_t) ** 2), 0.0))
    amplitude = np.linalg.norm(b[best : best + 1], axis=1)
    return _Fit(
        endpoint=endpoints[best].copy(), arrival_time=float(ends[best]),
        endpoint_std=end_std, arrival_std=t_std,
        start_time=float(t_first - cells[1, best] * duration[best]),
        duration=float(duration[best]), rms=math.sqrt(rms2 / x.shape[1]),
        peak_speed=float(_peak_speed(amplitude, duration[best : best + 1],
                                     cells[2, best : best + 1], kind)[0]),
    )


def _log_posterior(
    rss: Array, logs: Array, cfg: ReachPredictorConfig, eff: float, n_samples: int,
    sigma2: float,
) -> Array:
    """Log-posterior of grid cells (module docstring), up to a constant; ``sigma2`` is the
    squared residual per sample summed over the axes."""
    likelihood = -0.5 * eff * (rss / n_samples) / sigma2
    prior = -0.5 * ((logs - math.log(cfg.prior_duration_s)) / cfg.prior_log_std) ** 2
    return likelihood + prior
