"""Learning a DMP from one recorded human hand (``dmp-handover learn``, docs/cli.md).

The robot takes the role of one subject of a human-human recording (by default the receiver);
the DMP learns the three Cartesian dimensions of that subject's right hand, from the moment it
starts moving (detected from the data) to the exchange, in the robot's frame ``lwr_base``
(docs/ros_graph.md: origin at that subject's shoulder at the start of the recording, z up, x
horizontal toward the partner's shoulder). The DMP node runs in ``lwr_base`` with the goal being
the partner's hand in ``lwr_base`` and replaces x0 by the robot's own position at start, so the
file it loads must hold the shape with the robot's axes; the frame name is stored in the YAML.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from dmp_handover.errors import InputError, RecordingError
from dmp_handover.experiment.metrics import closest_approach_time, smooth_track
from dmp_handover.experiment.settings import (  # noqa: F401 - importable from here too
    DEFAULT_ALPHA,
    DEFAULT_N_BASIS,
    DEFAULT_SETTINGS,
    DmpSettings,
)
from dmp_handover.perception.segmentation import EXCHANGE_TOLERANCE_M, detect_reach_onset
from dmp_handover.transforms import Transform, lwr_base_in_mocap

SUBJECTS = ("receiver", "giver")
ROBOT_FRAME = "lwr_base"

#: Shoulders are averaged over the first this many seconds to place ``lwr_base`` (s).
SHOULDER_AVERAGE_S = 0.2

#: Cut-off of the zero-phase low-pass applied to the demonstration before learning (Hz).
DEMO_CUTOFF_HZ = 8.0


#: Markers the experiment needs: both right hands (the DMP and its goal) and both shoulders
#: (to place ``lwr_base``).
REQUIRED_MARKERS = (
    ("giver", "hand"), ("receiver", "hand"), ("giver", "shoulder"), ("receiver", "shoulder"),
)


def load_for_experiment(bag: Path):
    """Load a recording with the markers :data:`REQUIRED_MARKERS` (no skeleton decoding).

    Raises
    ------
    RecordingError
        The bag is missing, corrupt, or lacks one of the markers (names bag and topic).
    """
    from dmp_handover.recordings import load_recording

    return load_recording(Path(bag), required=REQUIRED_MARKERS, skeleton=False)


def partner_of(subject: str) -> str:
    """The other subject of a handover ("receiver" <-> "giver")."""
    if subject not in SUBJECTS:
        raise InputError(f"subject: expected one of {SUBJECTS}, got '{subject}'")
    return "giver" if subject == "receiver" else "receiver"


def robot_frame_in_mocap(rec, subject: str = "receiver") -> Transform:
    """Pose of ``lwr_base`` in ``mocap`` when the robot stands in for ``subject``.

    The shoulders are averaged over the first :data:`SHOULDER_AVERAGE_S` seconds of their
    tracks (both people stand still before the handover), then the frame of docs/ros_graph.md
    is built by :func:`dmp_handover.transforms.lwr_base_in_mocap` with the robot's shoulder as
    origin.

    Parameters
    ----------
    rec : Recording
        A loaded recording (``dmp_handover.recordings.load_recording``).
    subject : str
        The subject the robot replaces.

    Returns
    -------
    Transform
        ``T_mocap_lwrbase``.
    """
    partner = partner_of(subject)
    means = []
    for who in (subject, partner):
        track = rec.marker(who, "shoulder")
        early = track.t <= track.t[0] + SHOULDER_AVERAGE_S
        means.append(np.mean(track.position[early], axis=0))
    return lwr_base_in_mocap(means[0], means[1])


@functools.lru_cache(maxsize=32)
def _butter_2(normalised_cutoff: float) -> tuple[NDArray, NDArray]:
    """``scipy.signal.butter(2, normalised_cutoff)``, computed once per cut-off (read-only)."""
    from scipy.signal import butter  # imported on first use: scipy.signal is slow to import

    b, a = butter(2, normalised_cutoff)
    b.setflags(write=False)
    a.setflags(write=False)
    return b, a


def low_pass(t: NDArray, positions: NDArray, cutoff_hz: float = DEMO_CUTOFF_HZ) -> NDArray:
    """Zero-phase Butterworth low-pass of a measured track (offline only: it is not causal).

    The track is resampled on a uniform grid at its median sample interval, filtered forward
    and backward by a 2nd-order Butterworth filter (4th order, zero phase overall), and
    interpolated back on ``t``. Learning needs the demonstration's acceleration (eq 6, eq 10),
    which amplifies marker noise by :math:`\\omega^2`; human reaching has its content below
    a few Hz, so 8 Hz removes the noise and keeps the shape.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample times (s), strictly increasing.
    positions : ndarray, shape (N, d)
        Positions.
    cutoff_hz : float
        Cut-off frequency (Hz), below the Nyquist frequency of the median rate.

    Returns
    -------
    ndarray, shape (N, d)
        Filtered positions at ``t``.
    """
    dt = float(np.median(np.diff(t)))
    grid = np.arange(t[0], t[-1] + 0.5 * dt, dt)
    uniform = np.column_stack([np.interp(grid, t, positions[:, k]) for k in range(3)])
    nyquist = 0.5 / dt
    if not 0.0 < cutoff_hz < nyquist:
        raise ValueError(f"cutoff_hz: must be in (0, {nyquist:.1f}) Hz, got {cutoff_hz}")
    from scipy.signal import filtfilt

    b, a = _butter_2(cutoff_hz / nyquist)
    if grid.size <= 3 * max(len(a), len(b)):
        raise RecordingError("track too short to low-pass before learning")
    filtered = filtfilt(b, a, uniform, axis=0)
    return np.column_stack([np.interp(t, grid, filtered[:, k]) for k in range(3)])


@dataclass(frozen=True)
class Demonstration:
    """The learned segment of one hand: times since its onset and positions in ``lwr_base``."""

    source: str
    subject: str
    t: NDArray  # (N,) seconds since onset
    positions: NDArray  # (N, 3) metres in lwr_base, low-passed
    onset_time: float  # on the recording's clock
    end_time: float  # on the recording's clock
    end_from: str  # "exchange_time" or "closest approach"
    frame_in_mocap: Transform
    #: The subject's hand minus the partner's at the exchange (m, lwr_base; both de-noised):
    #: where the robot's hand must be relative to the observed hand (the object between them).
    exchange_offset: NDArray = field(default_factory=lambda: np.zeros(3))
    already_moving: bool = False  # the hand moved from the recording's first sample on
    #: The partner's hand up to the exchange (s on the recording's clock; m, lwr_base): what
    #: the exchange lag of the coupled timing is learned from (:func:`exchange_lag`).
    partner_t: NDArray | None = None
    partner_positions: NDArray | None = None


def exchange_lag(demo: Demonstration) -> float:
    """The exchange lag of a demonstration (s): its exchange time minus the partner's predicted
    arrival, the median over the reach of the causal predictions
    (:class:`~dmp_handover.control.goal_model.GoalModel`) that were reliable; 0 without any.

    ``timing: coupled`` adds it to the partner's predicted arrival: the taker takes the object
    that long after the giver's hand arrives (the transfer, and the prediction's own bias).
    Clipped to :data:`~dmp_handover.control.goal_model.MAX_EXCHANGE_LAG_S`.
    """
    from dmp_handover.control.goal_model import MAX_EXCHANGE_LAG_S, GoalModel, GoalModelConfig

    if demo.partner_t is None or demo.partner_positions is None:
        return 0.0
    inside = demo.partner_t <= demo.end_time + 1e-9
    model = GoalModel(3, GoalModelConfig(kind="observed", predict_arrival=True))
    arrivals = [e.arrival_time for e in model.update_many(demo.partner_t[inside],
                                                          demo.partner_positions[inside])
                if math.isfinite(e.arrival_time)]  # fmt: skip
    if not arrivals:
        return 0.0
    lag = demo.end_time - float(np.median(arrivals))
    return float(np.clip(lag, -MAX_EXCHANGE_LAG_S, MAX_EXCHANGE_LAG_S))


def exchange_time_of(rec) -> tuple[float, str]:
    """The recording's exchange time and where it came from.

    The ``/experiment/info`` exchange time if present (the synthetic model's meeting time, the
    KTH raw files' grip forces); otherwise the first time the two right hands come within
    :data:`~dmp_handover.perception.segmentation.EXCHANGE_TOLERANCE_M` of their closest
    approach (:func:`dmp_handover.experiment.metrics.closest_approach_time`): the object
    changes hands where the hands meet, and real hands stay about that close while both hold
    it.
    """
    if rec.exchange_time is not None:
        return float(rec.exchange_time), "exchange_time"
    a = rec.marker("receiver", "hand")
    b = rec.marker("giver", "hand")
    time = closest_approach_time(a.t, a.position, b.t, b.position,
                                 tolerance_m=EXCHANGE_TOLERANCE_M)
    return time, "closest approach"


def reach_onset(track, before: float):
    """The reach onset of a hand track before ``before`` (s), robust to real recordings.

    :func:`dmp_handover.perception.segmentation.detect_reach_onset` (held frames dropped,
    fidgeting skipped, a hand already moving starts at the first sample).
    """
    return detect_reach_onset(track.t, track.position, before=before)


#: A demonstration sampled more coarsely than this is resampled to it before learning (Hz):
#: the processed KTH files are at 24 Hz, about 25 samples a reach, fewer than the basis
#: functions; a cubic spline through the (low-passed) samples adds none of its own shape.
MIN_DEMO_RATE_HZ = 100.0


def _resampled(t: NDArray, y: NDArray) -> tuple[NDArray, NDArray]:
    """``(t, y)`` on a uniform grid of at least :data:`MIN_DEMO_RATE_HZ` (cubic spline)."""
    if t.size < 2 or float(np.median(np.diff(t))) <= 1.0 / MIN_DEMO_RATE_HZ + 1e-9:
        return t, y
    from scipy.interpolate import CubicSpline

    n = int(np.ceil((t[-1] - t[0]) * MIN_DEMO_RATE_HZ)) + 1
    grid = np.linspace(t[0], t[-1], n)
    return grid, CubicSpline(t, y, axis=0)(grid)


def extract_demonstration(rec, subject: str = "receiver") -> Demonstration:
    """The right-hand motion of ``subject`` from its detected onset to the exchange.

    Parameters
    ----------
    rec : Recording
        A loaded recording.
    subject : str
        Whose hand ("receiver" or "giver").

    Returns
    -------
    Demonstration

    Raises
    ------
    RecordingError
        If the hand never starts moving, or starts moving after the exchange.
    """
    frame = robot_frame_in_mocap(rec, subject)
    to_robot = frame.inverse()
    track = rec.marker(subject, "hand")
    end, end_from = exchange_time_of(rec)
    reach = reach_onset(track, end)
    if reach is None:
        raise RecordingError(f"{rec.path}: no motion of the {subject}'s hand found")
    onset = reach.time
    if end <= onset + 0.1:
        raise RecordingError(
            f"{rec.path}: the {subject}'s hand starts moving at {onset:.2f} s, not before the "
            f"exchange at {end:.2f} s"
        )
    smooth = low_pass(track.t, to_robot.apply(track.position))
    # the samples strictly between the two ends, none closer than a quarter of a sample period
    # to either (the onset is often a sample time itself: a duplicate would break the
    # derivatives of the learning)
    margin = 0.25 * float(np.median(np.diff(track.t)))
    inside = (track.t > onset + margin) & (track.t < end - margin)
    t = np.concatenate([[onset], track.t[inside], [end]])
    y = np.vstack(
        [
            smooth_track(track.t, smooth, [onset]),
            smooth[inside],
            smooth_track(track.t, smooth, [end]),
        ]
    )
    t, y = _resampled(t, y)
    partner = rec.marker(partner_of(subject), "hand")
    partner_xyz = to_robot.apply(partner.position)
    offset = y[-1] - smooth_track(partner.t, partner_xyz, [end])[0]
    return Demonstration(
        source=str(rec.path),
        subject=subject,
        t=t - onset,
        positions=y,
        onset_time=float(onset),
        end_time=float(end),
        end_from=end_from,
        frame_in_mocap=frame,
        exchange_offset=offset,
        already_moving=reach.already_moving,
        partner_t=partner.t,
        partner_positions=partner_xyz,
    )


def learn_demonstration(demo: Demonstration, settings: DmpSettings | None = None,
                        metadata: dict | None = None):
    """Learn the DMP of a demonstration with evaluation settings (default: the defaults).

    Parameters
    ----------
    demo : Demonstration
        From :func:`extract_demonstration`.
    settings : DmpSettings, optional
        :class:`~dmp_handover.experiment.settings.DmpSettings` (default
        :data:`~dmp_handover.experiment.settings.DEFAULT_SETTINGS`); the formulation is
        ``decoupled``.
    metadata : dict, optional
        Stored with the DMP (its YAML ``metadata`` section); ``exchange_offset`` (the
        demonstration's, m in lwr_base, see :class:`Demonstration`) is added unless given.

    Returns
    -------
    DMP
    """
    from dmp_handover.dmp import DMP

    s = DEFAULT_SETTINGS if settings is None else settings
    metadata = dict(metadata or {})
    metadata.setdefault("exchange_offset", [round(float(v), 6) for v in demo.exchange_offset])
    if "exchange_lag_s" not in metadata:
        metadata["exchange_lag_s"] = round(exchange_lag(demo), 4)
    return DMP.learn(
        demo.t,
        demo.positions,
        formulation="decoupled",
        n_basis=s.n_basis,
        K=s.K,
        D=s.D,
        alpha=s.alpha,
        mu=s.mu,
        sigma=s.sigma,
        kv=s.kv,
        metadata=metadata,
    )


def _offset3(value) -> NDArray:
    offset = np.asarray(value, dtype=float).reshape(-1)
    if offset.shape != (3,) or not np.all(np.isfinite(offset)):
        raise InputError(f"exchange_offset: expected 3 finite values (m), got {value!r}")
    return offset


def learn_from_bag(
    bag: Path, subject: str = "receiver", out_file: Path = Path("out/dmp.yaml"),
    exchange_offset=None, goal_model: str | None = None, timing: str | None = None,
) -> Path:
    """Learn a DMP from a recording and write its YAML (``dmp-handover learn``).

    The file holds the decoupled DMP with the evaluation defaults (mu = 0.7, sigma = 0.05 as the
    paper; K, D, kv from the sweep of ``dmp-handover evaluate``), learned in ``lwr_base``, and a
    ``metadata`` section naming the frame, the recording, the subject and the learned segment.

    Parameters
    ----------
    bag : Path
        A rosbag2 recording (docs/recordings.md).
    subject : str
        Whose right hand to learn ("receiver" default, or "giver").
    out_file : Path
        The YAML file to write (parents created).
    exchange_offset : array_like, shape (3,), optional
        Stored as ``metadata["exchange_offset"]`` instead of the demonstration's (an object
        of known size); m in lwr_base.
    goal_model, timing : str, optional
        The controller's options to store (``metadata["goal_model"]``, ``["timing"]``,
        :mod:`dmp_handover.control.goal_model`); None stores none (the controller then runs
        the paper's observed goal and fixed tau unless its settings say otherwise). The
        exchange lag of the coupled timing (``metadata["exchange_lag_s"]``,
        :func:`exchange_lag`) is stored in any case.

    Returns
    -------
    Path
        ``out_file``.

    Raises
    ------
    InputError, RecordingError
        If the subject is unknown or the recording cannot be used.
    """
    from dmp_handover.control.goal_model import GOAL_MODEL_KEY, TIMING_KEY, check_option

    options = {}
    for key, value in ((GOAL_MODEL_KEY, goal_model), (TIMING_KEY, timing)):
        if value is not None:
            try:
                options[key] = check_option(key, value)
            except ValueError as err:
                raise InputError(str(err)) from None
    partner_of(subject)
    rec = load_for_experiment(bag)
    demo = extract_demonstration(rec, subject)
    metadata = {
        "frame": ROBOT_FRAME,
        "units": "m, s",
        "source": Path(demo.source).name,
        "subject": subject,
        "segment": f"{subject}'s right hand from its detected onset to "
        + ("the exchange time" if demo.end_from == "exchange_time"
           else "the closest approach of the hands"),
        "onset_time_s": round(demo.onset_time, 4),
        "end_time_s": round(demo.end_time, 4),
        "lwr_base_in_mocap": {
            "position": [round(float(v), 6) for v in demo.frame_in_mocap.translation],
            "orientation_xyzw": [round(float(v), 9) for v in demo.frame_in_mocap.quaternion],
        },
        "exchange_offset": [round(float(v), 6) for v in (
            demo.exchange_offset if exchange_offset is None else _offset3(exchange_offset))],
        "exchange_offset_note": "the subject's hand minus the partner's at the exchange, m in "
        "lwr_base: the goal is the observed hand plus this",
        **options,
        "exchange_lag_s": round(exchange_lag(demo), 4),
        "exchange_lag_note": "the exchange time minus the partner's predicted arrival (s): "
        "timing coupled adds it to the prediction",
        "generated_by": "dmp-handover learn",
    }
    dmp = learn_demonstration(demo, metadata=metadata)
    out_file = Path(out_file)
    out_file.parent.mkdir(parents=True, exist_ok=True)
    dmp.save(out_file)
    return out_file
