"""Synthetic human-human handover recordings (``dmp-handover make-bags``).

A stand-in for the paper's Vicon recordings, which are not public: handovers drawn from
published human motor-control findings (:mod:`~dmp_handover.recordings.human_model`), recorded
by a simulated motion-capture system and Azure Kinect (:mod:`~dmp_handover.recordings.sensors`)
and written as rosbag2 MCAP bags of docs/recordings.md. Each parameter, its range and its
source are listed in ``docs/recordings.md`` and in :data:`PARAMETER_RANGES`.

Reproducible: sequence ``index`` of seed ``seed`` draws from its own
``numpy.random.SeedSequence([seed, index])``, split into independent streams for the motion,
the motion capture, the Kinect and the clock, so one sequence never shifts another and the same
seed gives the same bytes. ``make_bags(out, seed=0)`` regenerates the bundled ``bags/``.
"""

from __future__ import annotations

import json
import shutil
import sys
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dmp_handover.errors import RecordingError
from dmp_handover.recordings import contract
from dmp_handover.recordings.azure_kinect import JOINT_COUNT, marker_id
from dmp_handover.recordings.bag import RecordingWriter, jazzy_typestore
from dmp_handover.recordings.human_model import (
    HandoverModel,
    HandoverParameters,
    PersonParameters,
    minimum_jerk,
)
from dmp_handover.recordings.reader import INDEX_FILE
from dmp_handover.recordings.sensors import (
    CameraPose,
    KinectConfig,
    MarkerSamples,
    MocapConfig,
    SkeletonSamples,
    sample_mocap,
    sample_skeleton,
)

DEFAULT_COUNT = 10
EPOCH_NS = 1_700_000_000 * 1_000_000_000  # 2023-11-14T22:13:20Z: bags carry no wall-clock time
NAME_FORMAT = "handover_{index:02d}"
GENERATOR = "dmp_handover.recordings.synthesis"
_DEG = np.pi / 180.0
MAX_TRUNK_LEAN = 30.0 * _DEG  # forward trunk flexion allowed for far exchanges

# (low, high, unit, source): the ranges the sampling draws from (docs/recordings.md explains them)
PARAMETER_RANGES: dict[str, tuple[float, float, str, str]] = {
    "height": (1.60, 1.85, "m", "adult stature; shoulders at 0.818 H = 1.31-1.51 m (Winter 2009)"),
    "interpersonal_distance": (0.90, 1.30, "m", "Hansen et al. 2017"),
    "exchange_height": (0.90, 1.10, "m", "Hansen et al. 2017; Parastegari et al. 2017"),
    "exchange_offset_x": (-0.05, 0.05, "m", "site near the midpoint (Hansen et al. 2017)"),
    "exchange_offset_y": (-0.08, 0.08, "m", "lateral variety (0.08-0.15 m in 'lateral')"),
    "grasp_gap": (0.03, 0.05, "m", "palm centres either side of a small object"),
    "stillness": (0.60, 0.90, "s", "quiet standing before the giver's onset"),
    "giver_duration": (0.80, 1.30, "s", "reach durations (Flash & Hogan 1985; Hansen 2017)"),
    "receiver_duration": (0.80, 1.30, "s", "as above"),
    "peak_speed": (0.60, 1.20, "m/s", "bell-shaped peak hand speed (Flash & Hogan 1985)"),
    "receiver_lag": (0.20, 0.45, "s", "receiver starts after the giver (Hansen 2017)"),
    "giver_arrival_after_receiver": (-0.05, 0.15, "s", "partner lags (paper Fig. 6)"),
    "visual_latency": (0.09, 0.13, "s", "visual feedback ~100 ms (Elliott et al. 2010)"),
    "receiver_guess_error_x": (-0.04, 0.04, "m", "feed-forward toward a guess (Elliott 2010)"),
    "receiver_guess_error_yz": (-0.06, 0.06, "m", "as above"),
    "site_change": (0.08, 0.15, "m", "double step (Flash & Henis 1991)"),
    "site_change_onset": (0.35, 0.55, "T_g", "fraction of the giver's reach"),
    "site_change_duration": (0.45, 0.65, "s", "correction unit (Flash & Henis 1991)"),
    "transfer_duration": (0.30, 0.60, "s", "load transfer (Mason & MacKenzie 2005)"),
    "after_exchange": (0.60, 1.00, "s", "transfer + stillness until the end"),
    "yaw": (-5.0, 5.0, "deg", "partners not exactly facing"),
    "pair_offset": (-0.05, 0.05, "m", "pair not exactly on the mocap origin"),
    "trunk_lean_extra": (2.0, 6.0, "deg", "lean beyond what the reach needs"),
    "exchange_swivel": (-10.0, 15.0, "deg", "elbow swivel at the exchange"),
}

# The default set: scenario of each index (cycled for larger counts). 0 is the demonstration.
SCENARIOS: tuple[str, ...] = (
    "nominal",
    "late_giver",
    "near",
    "site_change",
    "far_late",
    "lateral_high",
    "low_slow",
    "site_change_late",
    "fast",
    "varied",
)
_SCENARIO_RANGES: dict[str, dict[str, tuple[float, float]]] = {
    "nominal": {
        "interpersonal_distance": (1.00, 1.10),
        "giver_arrival_after_receiver": (0.02, 0.08),
        "exchange_offset_y": (-0.04, 0.04),
        "exchange_height": (0.95, 1.05),
    },
    "late_giver": {"giver_arrival_after_receiver": (0.10, 0.15)},
    "near": {"interpersonal_distance": (0.90, 1.00)},
    "site_change": {},
    "far_late": {
        "interpersonal_distance": (1.20, 1.30),
        "giver_arrival_after_receiver": (0.08, 0.15),
    },
    "lateral_high": {"exchange_offset_y": (0.08, 0.15), "exchange_height": (1.03, 1.10)},
    "low_slow": {
        "exchange_height": (0.90, 0.96),
        "giver_duration": (1.15, 1.30),
        "peak_speed": (0.60, 0.90),
    },
    "site_change_late": {"giver_arrival_after_receiver": (0.06, 0.15)},
    "fast": {
        "giver_duration": (0.95, 1.10),
        "receiver_lag": (0.20, 0.26),
        "peak_speed": (0.85, 1.20),
    },
    "varied": {},
}
_SITE_CHANGE = {"site_change", "site_change_late"}


@dataclass(frozen=True)
class SensorSetup:
    """The recording set-up shared by the sequences of one ``make_bags`` call."""

    camera: CameraPose = field(default_factory=CameraPose)
    mocap: MocapConfig = field(default_factory=MocapConfig)
    kinect: KinectConfig = field(default_factory=KinectConfig)


@dataclass(frozen=True)
class Sequence:
    """One synthesised handover: its parameters, the model and what the sensors recorded."""

    name: str
    index: int
    seed: int
    scenario: str
    role: str
    model: HandoverModel
    markers: list[MarkerSamples]
    skeleton: SkeletonSamples
    setup: SensorSetup
    epoch_ns: int

    @property
    def info(self) -> dict[str, Any]:
        """The ``/experiment/info`` content."""
        return _info(self)


def _streams(seed: int, index: int) -> dict[str, np.random.Generator]:
    children = np.random.SeedSequence([seed, index]).spawn(4)
    return {
        name: np.random.default_rng(child)
        for name, child in zip(("motion", "mocap", "kinect", "clock"), children, strict=True)
    }


def _uniform(rng: np.random.Generator, ranges: dict[str, tuple[float, float]], key: str) -> float:
    low, high = ranges[key]
    return float(rng.uniform(low, high))


def _person(
    rng: np.random.Generator,
    ranges: dict[str, tuple[float, float]],
    base: tuple[float, float],
    facing: float,
    rest: dict[str, tuple[float, float]],
) -> PersonParameters:
    return PersonParameters(
        height=_uniform(rng, ranges, "height"),
        base=base,
        yaw=facing + _uniform(rng, ranges, "yaw") * _DEG,
        rest_flexion=float(rng.uniform(*rest["flexion"])) * _DEG,
        rest_abduction=float(rng.uniform(*rest["abduction"])) * _DEG,
        rest_elbow=float(rng.uniform(*rest["elbow"])) * _DEG,
        rest_rotation=float(rng.uniform(*rest["rotation"])) * _DEG,
        exchange_swivel=_uniform(rng, ranges, "exchange_swivel") * _DEG,
        base_lean=_uniform(rng, ranges, "trunk_lean_extra") * _DEG,
        sway_amplitude=float(rng.uniform(0.0005, 0.001)),
        sway_frequency=tuple(float(f) for f in rng.uniform(0.1, 0.6, size=3)),  # type: ignore[arg-type]
        sway_phase=tuple(float(p) for p in rng.uniform(0.0, 2 * np.pi, size=6)),  # type: ignore[arg-type]
    )


# resting right-arm postures, degrees: the giver holds the object low in front, the receiver's
# arm hangs relaxed by the hip
_GIVER_REST = {"flexion": (0, 10), "abduction": (5, 12), "elbow": (20, 40), "rotation": (10, 25)}
_RECEIVER_REST = {"flexion": (0, 10), "abduction": (4, 10), "elbow": (15, 35), "rotation": (5, 20)}


def _draw_parameters(
    rng: np.random.Generator, scenario: str
) -> tuple[HandoverParameters, dict[str, Any]]:
    ranges = {key: (low, high) for key, (low, high, _, _) in PARAMETER_RANGES.items()}
    ranges.update(_SCENARIO_RANGES[scenario])
    distance = _uniform(rng, ranges, "interpersonal_distance")
    centre = rng.uniform(*ranges["pair_offset"], size=2)
    giver = _person(rng, ranges, (centre[0] - distance / 2, centre[1]), 0.0, _GIVER_REST)
    receiver = _person(rng, ranges, (centre[0] + distance / 2, centre[1]), np.pi, _RECEIVER_REST)
    lateral = _uniform(rng, ranges, "exchange_offset_y")
    if scenario == "lateral_high" and rng.random() < 0.5:
        lateral = -lateral
    site = np.array(
        [
            centre[0] + _uniform(rng, ranges, "exchange_offset_x"),
            centre[1] + lateral,
            _uniform(rng, ranges, "exchange_height"),
        ]
    )
    initial = site.copy()
    change_time = None
    change_duration = _uniform(rng, ranges, "site_change_duration")
    stillness = _uniform(rng, ranges, "stillness")
    # timing: the receiver's feed-forward reach (duration T_r = T_g - lag - late) must itself be
    # a reach of the documented duration, so lag and lateness are drawn first and T_g within
    # what they leave
    arrival_after = _uniform(rng, ranges, "giver_arrival_after_receiver")
    t_r_low, t_r_high = ranges["receiver_duration"]
    t_g_low, t_g_high = ranges["giver_duration"]
    lag_low, lag_high = ranges["receiver_lag"]
    lag_high = min(lag_high, t_g_high - t_r_low - arrival_after)
    lag = float(rng.uniform(lag_low, max(lag_low, lag_high)))
    low = max(t_g_low, t_r_low + lag + arrival_after)
    high = min(t_g_high, t_r_high + lag + arrival_after)
    giver_duration = float(rng.uniform(low, high)) if high > low else low  # else rejected below
    if scenario in _SITE_CHANGE:
        direction = rng.normal(size=3) * np.array([0.4, 1.0, 0.8])
        jump = direction / np.linalg.norm(direction) * _uniform(rng, ranges, "site_change")
        initial = site - jump
        change_time = stillness + giver_duration * _uniform(rng, ranges, "site_change_onset")
    # the giver arrives `arrival_after` s after the receiver's feed-forward reach would end
    receiver_duration = giver_duration - lag - arrival_after
    guess = site + np.array(
        [
            _uniform(rng, ranges, "receiver_guess_error_x"),
            _uniform(rng, ranges, "receiver_guess_error_yz"),
            _uniform(rng, ranges, "receiver_guess_error_yz"),
        ]
    )
    transfer = _uniform(rng, ranges, "transfer_duration")
    after_low, after_high = ranges["after_exchange"]
    tail = float(rng.uniform(max(0.2, after_low - transfer), after_high - transfer))
    drift = np.array([rng.uniform(0.005, 0.015), 0.0, rng.uniform(-0.005, 0.01)])
    params = HandoverParameters(
        giver=giver,
        receiver=receiver,
        exchange_site=tuple(float(v) for v in site),  # type: ignore[arg-type]
        initial_site=tuple(float(v) for v in initial),  # type: ignore[arg-type]
        site_change_time=change_time,
        site_change_duration=change_duration,
        grasp_gap=_uniform(rng, ranges, "grasp_gap"),
        giver_onset=stillness,
        giver_duration=giver_duration,
        receiver_lag=lag,
        receiver_duration=receiver_duration,
        receiver_guess=tuple(float(v) for v in guess),  # type: ignore[arg-type]
        visual_latency=_uniform(rng, ranges, "visual_latency"),
        transfer_duration=transfer,
        transfer_drift=tuple(float(v) for v in drift),  # type: ignore[arg-type]
        tail_duration=tail,
    )
    checks = {
        "speed_low": ranges["peak_speed"][0],
        "speed_high": ranges["peak_speed"][1],
        "giver_duration": ranges["giver_duration"],
        "receiver_duration": ranges["receiver_duration"],
    }
    return params, checks


def reach_metrics(t: np.ndarray, position: np.ndarray, threshold: float = 0.05) -> dict[str, float]:
    """Onset, offset, duration and peak speed of the main movement of a hand path.

    The movement is where the speed exceeds ``threshold`` times its peak (5 % is a usual
    onset criterion for reaches); onset and offset are the edges of the above-threshold run
    containing the peak. For a single minimum-jerk reach of duration T the run lasts 0.88 T.

    Parameters
    ----------
    t : ndarray, shape (N,)
    position : ndarray, shape (N, 3)
    threshold : float
        Fraction of the peak speed.

    Returns
    -------
    dict
        ``onset``, ``offset``, ``duration`` (s) and ``peak_speed`` (m/s).
    """
    speed = np.linalg.norm(np.gradient(position, t, axis=0), axis=1)
    peak = int(np.argmax(speed))
    above = speed >= threshold * speed[peak]
    start = peak
    while start > 0 and above[start - 1]:
        start -= 1
    end = peak
    while end < len(t) - 1 and above[end + 1]:
        end += 1
    return {
        "onset": float(t[start]),
        "offset": float(t[end]),
        "duration": float(t[end] - t[start]),
        "peak_speed": float(speed[peak]),
    }


def _acceptable(model: HandoverModel, checks: dict[str, Any]) -> bool:
    """The physiological constraints of docs/recordings.md on the noise-free model."""
    p = model.params
    for key, value in (
        ("receiver_duration", p.receiver_duration),
        ("giver_duration", p.giver_duration),
    ):
        low, high = checks[key]
        if not low - 1e-9 <= value <= high + 1e-9:
            return False
    t = np.arange(0.0, model.end_time, 0.005)
    for subject in contract.SUBJECTS:
        arm = model.arm(subject, t)
        reach = reach_metrics(t, arm.palm)
        if not checks["speed_low"] <= reach["peak_speed"] <= checks["speed_high"]:
            return False
        if not 0.7 <= reach["duration"] <= 1.4:
            return False
        if np.max(arm.trunk_lean) > MAX_TRUNK_LEAN:
            return False
        extension = (
            np.linalg.norm(arm.palm - arm.shoulder, axis=1) / model.person(subject).arm_length
        )
        if np.max(extension) > 0.99:
            return False
    if p.site_change_time is not None:
        giver_end = p.site_change_time + p.site_change_duration
        if giver_end - p.giver_onset > 1.4:
            return False
    return True


def synthesize_sequence(
    seed: int,
    index: int,
    *,
    scenario: str | None = None,
    setup: SensorSetup | None = None,
    role: str | None = None,
) -> Sequence:
    """Draw and record one handover (no file is written).

    Parameters
    ----------
    seed : int
        Non-negative seed of the set.
    index : int
        Non-negative index of the sequence in the set.
    scenario : str, optional
        One of :data:`SCENARIOS`; default ``SCENARIOS[index % len(SCENARIOS)]``.
    setup : SensorSetup, optional
        Camera pose and sensor settings; default :class:`SensorSetup()`.
    role : str, optional
        ``"demonstration"`` or ``"test"``; default: demonstration for index 0.

    Returns
    -------
    Sequence

    Raises
    ------
    ValueError
        Negative ``seed`` / ``index`` or unknown ``scenario``.
    """
    if int(seed) != seed or seed < 0:
        raise ValueError(f"seed: expected a non-negative integer, got {seed!r}")
    if int(index) != index or index < 0:
        raise ValueError(f"index: expected a non-negative integer, got {index!r}")
    scenario = SCENARIOS[index % len(SCENARIOS)] if scenario is None else scenario
    if scenario not in _SCENARIO_RANGES:
        raise ValueError(f"scenario: expected one of {sorted(_SCENARIO_RANGES)}, got {scenario!r}")
    setup = SensorSetup() if setup is None else setup
    streams = _streams(int(seed), int(index))
    for _ in range(500):
        params, checks = _draw_parameters(streams["motion"], scenario)
        try:
            model = HandoverModel(params)
        except ValueError:
            continue
        if _acceptable(model, checks):
            break
    else:  # pragma: no cover - the ranges are wide enough; a failure here is a bug
        raise RuntimeError(f"no acceptable handover drawn for seed {seed}, index {index}")
    epoch_ns = EPOCH_NS + int(streams["clock"].integers(0, 30 * 86_400)) * 1_000_000_000
    return Sequence(
        name=NAME_FORMAT.format(index=index),
        index=int(index),
        seed=int(seed),
        scenario=scenario,
        role=role if role is not None else ("demonstration" if index == 0 else "test"),
        model=model,
        markers=sample_mocap(model, setup.mocap, streams["mocap"]),
        skeleton=sample_skeleton(model, setup.camera, setup.kinect, streams["kinect"]),
        setup=setup,
        epoch_ns=epoch_ns,
    )


# ------------------------------------------------------------------------- messages
def _rounded(value: Any, digits: int = 6) -> Any:
    if isinstance(value, float):
        return round(value, digits)
    if isinstance(value, dict):
        return {k: _rounded(v, digits) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_rounded(v, digits) for v in value]
    if isinstance(value, np.ndarray):
        return _rounded(value.tolist(), digits)
    if isinstance(value, np.floating):
        return round(float(value), digits)
    return value


def _person_info(person: PersonParameters) -> dict[str, Any]:
    info = asdict(person)
    info["shoulder_height"] = float(person.rest_shoulder[2])
    info["upper_arm_length"] = person.upper_arm
    info["forearm_to_palm_length"] = person.forearm_to_palm
    return info


def _info(sequence: Sequence) -> dict[str, Any]:
    model = sequence.model
    p = model.params
    t = np.arange(0.0, model.end_time, 0.005)
    reaches = {s: reach_metrics(t, model.palm(s, t)) for s in contract.SUBJECTS}
    giver_arrival = p.giver_onset + p.giver_duration
    if p.site_change_time is not None:
        giver_arrival = max(giver_arrival, p.site_change_time + p.site_change_duration)
    receiver_ff_arrival = p.receiver_onset + p.receiver_duration
    params = asdict(p)
    params["giver"] = _person_info(p.giver)
    params["receiver"] = _person_info(p.receiver)
    return _rounded(
        {
            "sequence": sequence.name,
            "role": sequence.role,
            "scenario": sequence.scenario,
            "exchange_time": model.exchange_time,
            "camera_in_mocap": {
                "position": list(sequence.setup.camera.position),
                "orientation": sequence.setup.camera.quaternion.tolist(),
            },
            "generator": GENERATOR,
            "seed": sequence.seed,
            "index": sequence.index,
            "units": "m, s, rad; times in seconds since the first message",
            "onset_time": {"giver": p.giver_onset, "receiver": p.receiver_onset},
            "transfer_end_time": model.exchange_time + p.transfer_duration,
            "end_time": model.end_time,
            "interpersonal_distance": float(
                np.linalg.norm(np.subtract(p.receiver.base, p.giver.base))
            ),
            "giver_arrival_after_receiver": giver_arrival - receiver_ff_arrival,
            "reach": reaches,
            "parameters": params,
            "sensors": {
                "mocap": asdict(sequence.setup.mocap),
                "kinect": asdict(sequence.setup.kinect),
                "camera_look_at": list(sequence.setup.camera.look_at),
            },
        }
    )


class _Messages:
    """Builders of the rosbags message objects of the contract."""

    def __init__(self) -> None:
        types = jazzy_typestore().types
        self.t = types
        self.empty_image = types["sensor_msgs/msg/CompressedImage"](
            header=self.header(0, ""), format="", data=np.zeros(0, dtype=np.uint8)
        )
        self.empty_mesh = types["visualization_msgs/msg/MeshFile"](
            filename="", data=np.zeros(0, dtype=np.uint8)
        )

    def header(self, stamp_ns: int, frame_id: str) -> Any:
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        return self.t["std_msgs/msg/Header"](
            stamp=self.t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame_id
        )

    def pose(self, position: np.ndarray, orientation: np.ndarray) -> Any:
        t = self.t
        return t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](
                x=float(position[0]), y=float(position[1]), z=float(position[2])
            ),
            orientation=t["geometry_msgs/msg/Quaternion"](
                x=float(orientation[0]), y=float(orientation[1]),
                z=float(orientation[2]), w=float(orientation[3]),
            ),
        )  # fmt: skip

    def pose_stamped(self, stamp_ns: int, position: np.ndarray, orientation: np.ndarray) -> Any:
        return self.t[contract.POSE_STAMPED](
            header=self.header(stamp_ns, contract.MOCAP_FRAME),
            pose=self.pose(position, orientation),
        )

    def joint_marker(
        self, header: Any, body_id: int, joint: int, position: np.ndarray, orientation: np.ndarray
    ) -> Any:
        """One joint as the Azure Kinect ROS driver publishes it."""
        t = self.t
        palette = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (1.0, 1.0, 0.0))
        r, g, b = palette[body_id % len(palette)]
        return t["visualization_msgs/msg/Marker"](
            header=header, ns="", id=marker_id(body_id, joint), type=2, action=0,
            pose=self.pose(position, orientation),
            scale=t["geometry_msgs/msg/Vector3"](x=0.05, y=0.05, z=0.05),
            color=t["std_msgs/msg/ColorRGBA"](r=r, g=g, b=b, a=1.0),
            lifetime=t["builtin_interfaces/msg/Duration"](sec=0, nanosec=250_000_000),
            frame_locked=False, points=[], colors=[], texture_resource="",
            texture=self.empty_image, uv_coordinates=[], text="", mesh_resource="",
            mesh_file=self.empty_mesh, mesh_use_embedded_materials=False,
        )  # fmt: skip

    def marker_array(self, markers: list[Any]) -> Any:
        return self.t[contract.MARKER_ARRAY](markers=markers)

    def string(self, text: str) -> Any:
        return self.t[contract.STRING](data=text)


def sequence_messages(sequence: Sequence) -> list[tuple[int, str, Any]]:
    """All messages of a sequence as ``(log_time_ns, topic, message)``, in log-time order.

    The first message is ``/experiment/info`` at the sequence's epoch (time 0); capture stamps
    are ``epoch + t``, log times add each sensor's latency.
    """
    info = json.dumps(sequence.info, sort_keys=True)
    return recording_messages(info, sequence.markers, sequence.skeleton, sequence.epoch_ns)


def recording_messages(
    info: str, markers: list[MarkerSamples], skeleton: SkeletonSamples, epoch: int
) -> list[tuple[int, str, Any]]:
    """The messages of recorded samples as ``(log_time_ns, topic, message)``, in log order.

    ``info`` (JSON) is ``/experiment/info`` at ``epoch``; each marker sample and skeleton frame
    is stamped ``epoch + t`` and logged after its delay. Shared by the synthesis and the
    importers of real recordings (:mod:`dmp_handover.recordings.kth`).
    """
    build = _Messages()
    ns = 1e9
    messages: list[tuple[int, int, str, Any]] = []  # (log time, tie-break, topic, message)
    messages.append((epoch, 0, contract.INFO_TOPIC, build.string(info)))
    for order, track in enumerate(markers, start=1):
        for k in range(track.t.shape[0]):
            stamp = epoch + round(track.t[k] * ns)
            log = stamp + round(track.log_delay[k] * ns)
            msg = build.pose_stamped(stamp, track.position[k], track.orientation[k])
            messages.append((log, order, track.topic, msg))
    order = len(markers) + 1
    for f in range(skeleton.t.shape[0]):
        stamp = epoch + round(skeleton.t[f] * ns)
        log = stamp + round(skeleton.log_delay[f] * ns)
        joints = []
        if skeleton.body_id[f] >= 0:
            header = build.header(stamp, contract.CAMERA_FRAME)
            for joint in range(JOINT_COUNT):
                if skeleton.tracked[f, joint]:
                    joints.append(
                        build.joint_marker(
                            header,
                            int(skeleton.body_id[f]),
                            joint,
                            skeleton.position[f, joint],
                            skeleton.orientation[f],
                        )
                    )
        messages.append((log, order, contract.SKELETON_TOPIC, build.marker_array(joints)))
    messages.sort(key=lambda m: (m[0], m[1]))
    return [(log, topic, msg) for log, _, topic, msg in messages]


_TOPIC_TYPES = (
    [(contract.INFO_TOPIC, contract.STRING)]
    + [
        (contract.mocap_topic(subject, segment), contract.POSE_STAMPED)
        for subject in contract.SUBJECTS
        for segment in contract.SEGMENTS
    ]
    + [(contract.SKELETON_TOPIC, contract.MARKER_ARRAY)]
)


def write_sequence(sequence: Sequence, path: str | Path, *, storage: str = "mcap") -> Path:
    """Write a sequence as a rosbag2 bag (MCAP, zstd chunks; or sqlite3).

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    RecordingError
        ``path`` exists.
    """
    custom = {"generator": GENERATOR, "seed": str(sequence.seed), "sequence": sequence.name}
    return write_messages(
        Path(path), json.dumps(sequence.info, sort_keys=True), sequence.markers,
        sequence.skeleton, sequence.epoch_ns, custom, storage=storage,
    )


def write_messages(
    path: Path,
    info: str,
    markers: list[MarkerSamples],
    skeleton: SkeletonSamples,
    epoch: int,
    custom: dict[str, str],
    *,
    storage: str = "mcap",
) -> Path:
    """Write recorded samples (:func:`recording_messages`) as a rosbag2 bag of the contract.

    Raises
    ------
    RecordingError
        ``path`` exists.
    """
    compression = "zstd" if storage == "mcap" else None
    with RecordingWriter(
        path, storage=storage, compression=compression, custom_data=custom
    ) as writer:
        for topic, msgtype in _TOPIC_TYPES:
            writer.add_connection(topic, msgtype)
        for log, topic, message in recording_messages(info, markers, skeleton, epoch):
            writer.write(topic, log, message)
    return path


# ------------------------------------------------------------------------- the set
def _bag_size(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def _fmt(value: float, digits: int = 2) -> str:
    return f"{value:.{digits}f}"


_README_INTRO = """\
# Bundled handover recordings

Synthetic human-human handovers standing in for the paper's Vicon recordings (not public).
Generated by `dmp-handover make-bags --seed {seed} --out bags` (`{generator}`); the model, its
parameters and their sources are in `docs/recordings.md`, and so is the format
(rosbag2, MCAP with zstd chunks). `index.json` lists the sequences and marks the demonstration
to learn from.

Each bag holds `/mocap/{{giver,receiver}}/{{shoulder,elbow,hand}}` (PoseStamped, 100 Hz, frame
`mocap`: origin on the floor between the partners, x from giver to receiver, z up),
`/body_tracking_data` (the giver's 32-joint Azure Kinect skeleton, 30 Hz, frame
`depth_camera_link`) and `/experiment/info` (JSON: `exchange_time`, `camera_in_mocap`, every
parameter below and more).

Real recordings: `kth/` holds real human-human handovers (KTH, imported by `dmp-handover
import-kth`, marked real in `kth/index.json`, listed in `kth/README.md`) from P. Khanna,
M. Björkman, C. Smith, "A Multimodal Data Set of Human Handovers with Design Implications for
Human-Robot Handovers", IEEE RO-MAN 2023, doi:10.1109/RO-MAN57019.2023.10309537 (MIT licence,
`kth/LICENSE.handovers_dataset`), pre-processed files from STLHandovers (J. Fredberg, KTH 2023,
MIT licence, `kth/LICENSE.STLHandovers`). `make-bags` leaves `kth/` alone.

Columns: d = distance between the partners (m); site = exchange site, the object's centre
(x, y, z in m); H = heights giver/receiver (m); T_g, T_r = durations of the giver's and the
receiver's primary minimum-jerk reaches (s); lag = receiver onset after giver onset (s);
late = how much later the giver's hand arrives than the receiver's feed-forward reach would
(s); change = size of the giver's mid-motion change of site (m); t_x = exchange time, seconds
since the first message; v = measured peak hand speeds giver/receiver (m/s).
"""
_README_COLUMNS = (
    "sequence", "role", "scenario", "d", "site", "H", "T_g", "T_r", "lag", "late", "change",
    "t_x", "v", "duration", "size",
)  # fmt: skip


def _readme(sequences: list[Sequence], seed: int, sizes: dict[str, int]) -> str:
    total = sum(sizes.values())
    lines = [
        _README_INTRO.format(seed=seed, generator=GENERATOR),
        "| " + " | ".join(_README_COLUMNS) + " |",
        "|" + "---|" * len(_README_COLUMNS),
    ]
    for seq in sequences:
        info = seq.info
        p = seq.model.params
        change = (
            _fmt(float(np.linalg.norm(np.subtract(p.exchange_site, p.initial_site))))
            if p.site_change_time is not None
            else "-"
        )
        speeds = info["reach"]["giver"]["peak_speed"], info["reach"]["receiver"]["peak_speed"]
        cells = (
            seq.name,
            seq.role,
            seq.scenario,
            _fmt(info["interpersonal_distance"]),
            "(" + ", ".join(_fmt(v) for v in p.exchange_site) + ")",
            f"{_fmt(p.giver.height)}/{_fmt(p.receiver.height)}",
            _fmt(p.giver_duration),
            _fmt(p.receiver_duration),
            _fmt(p.receiver_lag),
            _fmt(info["giver_arrival_after_receiver"]),
            change,
            _fmt(seq.model.exchange_time),
            f"{_fmt(speeds[0])}/{_fmt(speeds[1])}",
            f"{_fmt(seq.model.end_time)} s",
            f"{sizes[seq.name] / 1024:.0f} KiB",
        )
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", f"Total size: {total / 1024:.0f} KiB.", ""]
    return "\n".join(lines)


def _index(sequences: list[Sequence], seed: int) -> dict[str, Any]:
    demo = next(s.name for s in sequences if s.role == "demonstration")
    return {
        "generator": GENERATOR,
        "seed": seed,
        "demonstration": demo,
        "sequences": [
            {
                "name": s.name,
                "path": s.name,
                "role": s.role,
                "scenario": s.scenario,
                "exchange_time": round(s.model.exchange_time, 6),
                "duration": round(s.model.end_time, 6),
            }
            for s in sequences
        ],
    }


def _replace_bag(target: Path) -> None:
    if not target.exists():
        return
    if target.is_dir() and (target / "metadata.yaml").exists():
        shutil.rmtree(target)
        return
    raise RecordingError(f"recording {target}: exists and is not a rosbag2 bag; not replacing it")


def make_bags(
    out_dir: Path,
    seed: int = 0,
    count: int | None = None,
    *,
    setup: SensorSetup | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[Path]:
    """Synthesise ``count`` handover recordings into ``out_dir`` (``dmp-handover make-bags``).

    Writes ``out_dir/handover_NN/`` (rosbag2 MCAP), ``out_dir/index.json`` (the sequences and
    the demonstration, ``handover_00``) and ``out_dir/README.md`` (each sequence's parameters).
    An existing bag of the same name is replaced; nothing else is touched. The output depends on
    ``seed``, ``count`` and ``setup`` only: ``make_bags(Path("bags"), seed=0)`` regenerates the
    bundled recordings message for message (same messages, log times and metadata; see
    :func:`~dmp_handover.recordings.bag.recording_differences`: the compressed bytes depend on
    the zstd version as well).

    Parameters
    ----------
    out_dir : Path
        Output directory (created if missing).
    seed : int
        Non-negative seed.
    count : int, optional
        Number of sequences, >= 1; default :data:`DEFAULT_COUNT` (10).
    setup : SensorSetup, optional
        Camera pose and sensor settings.
    progress : callable, optional
        Receives one line per written bag; default prints to stderr.

    Returns
    -------
    list of Path
        The bag directories, in index order.

    Raises
    ------
    ValueError
        Bad ``seed`` or ``count``.
    RecordingError
        A target path exists and is not a bag.
    """
    count = DEFAULT_COUNT if count is None else count
    if int(count) != count or count < 1:
        raise ValueError(f"count: expected a positive integer, got {count!r}")
    if int(seed) != seed or seed < 0:
        raise ValueError(f"seed: expected a non-negative integer, got {seed!r}")
    report = progress if progress is not None else (lambda line: print(line, file=sys.stderr))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    sequences: list[Sequence] = []
    paths: list[Path] = []
    sizes: dict[str, int] = {}
    for index in range(int(count)):
        sequence = synthesize_sequence(int(seed), index, setup=setup)
        target = out_dir / sequence.name
        staging = out_dir / ".make-bags.partial"  # write aside, then move into place
        partial = staging / sequence.name
        if partial.exists():
            shutil.rmtree(partial)
        write_sequence(sequence, partial)
        _replace_bag(target)
        partial.rename(target)
        sequences.append(sequence)
        paths.append(target)
        sizes[sequence.name] = _bag_size(target)
        report(f"make-bags: {index + 1}/{count} {target} ({sizes[sequence.name] / 1024:.0f} KiB)")
    shutil.rmtree(out_dir / ".make-bags.partial", ignore_errors=True)
    (out_dir / INDEX_FILE).write_text(
        json.dumps(_index(sequences, int(seed)), indent=2) + "\n", encoding="utf-8"
    )
    (out_dir / "README.md").write_text(_readme(sequences, int(seed), sizes), encoding="utf-8")
    return paths


__all__ = [
    "DEFAULT_COUNT",
    "PARAMETER_RANGES",
    "SCENARIOS",
    "SensorSetup",
    "Sequence",
    "make_bags",
    "minimum_jerk",
    "reach_metrics",
    "sequence_messages",
    "synthesize_sequence",
    "write_sequence",
]
