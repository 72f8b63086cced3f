"""What a motion-capture system and an Azure Kinect would record of a :class:`HandoverModel`.

Sampling, noise, dropped samples, latency and tracking losses; no ROS messages (those are made
in :mod:`dmp_handover.recordings.synthesis`). Every random draw comes from the generator passed
in, so a sequence is reproducible from its seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dmp_handover.recordings import contract
from dmp_handover.recordings.azure_kinect import JOINT_COUNT, JOINT_INDEX
from dmp_handover.recordings.human_model import HandoverModel, rotation_to_quaternion

# joints of the giver's right hand that the body tracker loses most (small, fast, occluded)
HAND_CHAIN = tuple(
    JOINT_INDEX[n] for n in ("WRIST_RIGHT", "HAND_RIGHT", "HANDTIP_RIGHT", "THUMB_RIGHT")
)
EXTREMITIES = tuple(
    JOINT_INDEX[n]
    for n in ("HANDTIP_LEFT", "THUMB_LEFT", "FOOT_LEFT", "FOOT_RIGHT", "EAR_LEFT", "EAR_RIGHT")
)


@dataclass(frozen=True)
class CameraPose:
    """Pose of ``depth_camera_link`` (x right, y down, z forward) in ``mocap``, by look-at.

    The default stands behind and beside the receiver (where the robot is) at 1.8 m, looking at
    the giver's chest, about 2 m from the giver and clear of the receiver's shoulder.

    Parameters
    ----------
    position : tuple of float
        Camera origin in ``mocap``, m.
    look_at : tuple of float
        A point on the optical axis, m.
    """

    position: tuple[float, float, float] = (1.2, 0.8, 1.8)
    look_at: tuple[float, float, float] = (-0.5, 0.0, 1.1)

    def __post_init__(self) -> None:
        forward = np.subtract(self.look_at, self.position)
        if np.linalg.norm(forward) < 1e-6:
            raise ValueError("look_at: must differ from position")
        if np.linalg.norm(np.cross(forward, [0.0, 0.0, 1.0])) < 1e-6 * np.linalg.norm(forward):
            raise ValueError("look_at: the camera must not look straight up or down")

    @property
    def rotation(self) -> np.ndarray:
        """Columns: the camera's x (right), y (down), z (forward) axes in ``mocap``, (3, 3)."""
        z = np.subtract(self.look_at, self.position).astype(float)
        z /= np.linalg.norm(z)
        x = np.cross(z, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        return np.stack([x, y, z], axis=1)

    @property
    def quaternion(self) -> np.ndarray:
        """Orientation ``(x, y, z, w)`` of the camera frame in ``mocap``."""
        return rotation_to_quaternion(self.rotation[None])[0]

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """Points (..., 3) from ``mocap`` to ``depth_camera_link``."""
        return (np.asarray(points, dtype=float) - np.asarray(self.position)) @ self.rotation

    def to_mocap(self, points: np.ndarray) -> np.ndarray:
        """Points (..., 3) from ``depth_camera_link`` to ``mocap``."""
        return np.asarray(points, dtype=float) @ self.rotation.T + np.asarray(self.position)


@dataclass(frozen=True)
class MocapConfig:
    """Marker-based motion capture (Vicon-like).

    Attributes
    ----------
    rate_hz : float
        Frame rate (the paper's Vicon data; 100 Hz is a common setting).
    noise_m : float
        White position noise, standard deviation per axis (sub-millimetre for Vicon).
    drop_probability : float
        Probability that one sample of one marker is missing (isolated drop-outs).
    occlusion_rate : float
        Expected number of short occlusions per marker and sequence.
    occlusion_samples : tuple of int
        Range of the length of an occlusion, samples (inclusive).
    latency_s : tuple of float
        Range of the delay from capture to log time of each message, s.
    """

    rate_hz: float = 100.0
    noise_m: float = 0.00015
    drop_probability: float = 0.004
    occlusion_rate: float = 0.4
    occlusion_samples: tuple[int, int] = (2, 8)
    latency_s: tuple[float, float] = (0.003, 0.006)


@dataclass(frozen=True)
class KinectConfig:
    """Azure Kinect body tracking of the giver.

    Attributes
    ----------
    rate_hz : float
        Body-tracking frame rate (30 Hz).
    noise_m : tuple of float
        White joint noise per camera axis (x, y, z = depth), standard deviation, m.
    joint_bias_m : float
        Standard deviation per axis of the constant offset between a tracked joint and the true
        joint centre (the model's marker), clipped at 3 cm.
    latency_s : tuple of float
        Range of the sequence's mean delay from capture to log time, s.
    latency_jitter_s : float
        Standard deviation of the per-frame delay around that mean, s.
    body_losses : tuple of int
        Range of the number of frames runs without any body (inclusive).
    body_loss_frames : tuple of int
        Range of the length of such a run, frames.
    joint_losses : tuple of int
        Range of the number of runs where the right hand's joints are missing.
    joint_loss_frames : tuple of int
        Range of their length, frames.
    extremity_drop_probability : float
        Probability per frame that one extremity joint (finger tips, feet, ears) is missing.
    first_body_id : int
        Body id of the first track; the tracker gives a new id after a whole-body loss.
    """

    rate_hz: float = 30.0
    noise_m: tuple[float, float, float] = (0.004, 0.004, 0.008)
    joint_bias_m: float = 0.012
    latency_s: tuple[float, float] = (0.035, 0.065)
    latency_jitter_s: float = 0.003
    body_losses: tuple[int, int] = (0, 1)
    body_loss_frames: tuple[int, int] = (3, 6)
    joint_losses: tuple[int, int] = (0, 2)
    joint_loss_frames: tuple[int, int] = (2, 5)
    extremity_drop_probability: float = 0.02
    first_body_id: int = 1


@dataclass(frozen=True)
class MarkerSamples:
    """The recorded samples of one marker (only the samples that were seen)."""

    topic: str
    t: np.ndarray  # (N,) capture time, s from the sequence start
    log_delay: np.ndarray  # (N,) log time - capture time, s
    position: np.ndarray  # (N, 3) m in mocap
    orientation: np.ndarray  # (N, 4) xyzw


@dataclass(frozen=True)
class SkeletonSamples:
    """The recorded body-tracking frames (every frame, possibly without a body)."""

    t: np.ndarray  # (F,) capture time, s from the sequence start
    log_delay: np.ndarray  # (F,) s
    body_id: np.ndarray  # (F,) int, -1 when no body was tracked
    position: np.ndarray  # (F, 32, 3) m in depth_camera_link (float32 precision)
    orientation: np.ndarray  # (F, 4) xyzw, the trunk's orientation in the camera frame
    tracked: np.ndarray  # (F, 32) bool


def _runs(
    rng: np.random.Generator,
    n: int,
    count: int,
    length: tuple[int, int],
    occupied: np.ndarray | None = None,
    separation: int = 0,
) -> np.ndarray:
    """Boolean mask (n,) with ``count`` runs of random length in ``length`` (inclusive).

    With ``occupied``, a run keeps ``separation`` samples away from the samples already set
    there (and from the other new runs), so that losses stay short; ``occupied`` is updated.
    """
    mask = np.zeros(n, dtype=bool)
    taken = np.zeros(n, dtype=bool) if occupied is None else occupied
    for _ in range(count):
        size = int(rng.integers(length[0], length[1] + 1))
        for _attempt in range(50):
            start = int(rng.integers(0, max(1, n - size)))
            window = taken[max(0, start - separation) : start + size + separation]
            if not np.any(window):
                break
        else:
            continue  # no room left: fewer losses
        mask[start : start + size] = True
        taken[start : start + size] = True
    return mask


def sample_mocap(
    model: HandoverModel, config: MocapConfig, rng: np.random.Generator
) -> list[MarkerSamples]:
    """Sample the six right-arm markers (shoulder, elbow, hand of both partners).

    Each marker is the segment's joint centre (shoulder, elbow, palm centre) with the segment's
    orientation (upper arm, forearm, hand), as a Vicon segment pose; samples at
    ``k / rate_hz`` up to the end of the sequence, white noise, isolated drops and short
    occlusions that remove samples.
    """
    n = int(np.floor(model.end_time * config.rate_hz)) + 1
    t = np.arange(n) / config.rate_hz
    out: list[MarkerSamples] = []
    for subject in contract.SUBJECTS:
        arm = model.arm(subject, t)
        upper_q = rotation_to_quaternion(arm.upper_arm_frame)
        fore_q = rotation_to_quaternion(arm.forearm_frame)
        poses = {
            "shoulder": (arm.shoulder, upper_q),
            "elbow": (arm.elbow, fore_q),
            "hand": (arm.palm, fore_q),
        }
        for segment in contract.SEGMENTS:
            position, orientation = poses[segment]
            noisy = position + rng.normal(0.0, config.noise_m, size=position.shape)
            seen = rng.random(n) >= config.drop_probability
            occlusions = int(rng.poisson(config.occlusion_rate))
            seen &= ~_runs(rng, n, occlusions, config.occlusion_samples)
            seen[0] = True  # the first frame is seen: recordings start on a full frame
            delay = rng.uniform(*config.latency_s, size=n)
            out.append(
                MarkerSamples(
                    topic=contract.mocap_topic(subject, segment),
                    t=t[seen],
                    log_delay=delay[seen],
                    position=noisy[seen],
                    orientation=orientation[seen],
                )
            )
    return out


def sample_skeleton(
    model: HandoverModel,
    camera: CameraPose,
    config: KinectConfig,
    rng: np.random.Generator,
) -> SkeletonSamples:
    """Sample the giver's 32-joint skeleton in ``depth_camera_link``.

    Frames at a random phase then every ``1 / rate_hz``; each tracked joint is the model's
    joint plus a constant per-joint bias plus white noise (larger in depth), rounded to float32
    as the Azure Kinect SDK delivers it; runs of frames without any body (after which the body
    gets a new id) and runs without the right hand's joints.
    """
    period = 1.0 / config.rate_hz
    phase = float(rng.uniform(0.0, period))
    t = np.arange(phase, model.end_time, period)
    n = t.shape[0]
    joints = model.skeleton("giver", t)  # (F, 32, 3) in mocap
    bias = np.clip(rng.normal(0.0, config.joint_bias_m, size=(JOINT_COUNT, 3)), -0.03, 0.03)
    in_camera = camera.to_camera(joints + bias)
    in_camera = in_camera + rng.normal(0.0, 1.0, size=in_camera.shape) * np.asarray(config.noise_m)
    in_camera = (in_camera * 1000.0).astype(np.float32) / np.float32(1000.0)  # SDK: float32 mm

    mean_latency = float(rng.uniform(*config.latency_s))
    delay = mean_latency + rng.normal(0.0, config.latency_jitter_s, size=n)
    delay = np.clip(delay, 0.5 * mean_latency, 1.5 * mean_latency)

    body_loss_count = int(rng.integers(config.body_losses[0], config.body_losses[1] + 1))
    occupied = np.zeros(n, dtype=bool)  # frames already lost: later losses keep away
    separation = round(config.rate_hz / 3)  # >= 1/3 s of tracking between losses
    lost = _runs(rng, n, body_loss_count, config.body_loss_frames, occupied, separation)
    body_id = np.full(n, config.first_body_id, dtype=int)
    current = config.first_body_id
    for i in range(n):
        if lost[i]:
            body_id[i] = -1
        elif i > 0 and lost[i - 1]:
            current += 1  # re-acquired as a new body
            body_id[i] = current
        else:
            body_id[i] = current

    tracked = np.ones((n, JOINT_COUNT), dtype=bool)
    hand_losses = int(rng.integers(config.joint_losses[0], config.joint_losses[1] + 1))
    for _ in range(hand_losses):
        run = _runs(rng, n, 1, config.joint_loss_frames, occupied, separation)
        chain = np.array(HAND_CHAIN[int(rng.integers(0, 2)) :])  # from the wrist or the hand on
        tracked[np.ix_(run, chain)] = False
    drops = rng.random((n, len(EXTREMITIES))) < config.extremity_drop_probability
    tracked[:, list(EXTREMITIES)] &= ~drops
    tracked[lost] = False

    giver = model.person("giver")
    trunk = np.stack([giver.forward, giver.left, np.array([0.0, 0.0, 1.0])], axis=1)
    trunk_q = rotation_to_quaternion((camera.rotation.T @ trunk)[None])[0]
    return SkeletonSamples(
        t=t,
        log_delay=delay,
        body_id=body_id,
        position=in_camera.astype(float),
        orientation=np.tile(trunk_q, (n, 1)),
        tracked=tracked,
    )
