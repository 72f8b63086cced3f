"""Real human-human handovers of the KTH data set as recordings of the contract (``import-kth``).

The data set: P. Khanna, M. Björkman, C. Smith, "A Multimodal Data Set of Human Handovers with
Design Implications for Human-Robot Handovers", IEEE RO-MAN 2023, pp. 1843-1850,
doi:10.1109/RO-MAN57019.2023.10309537 (MIT licence); the pre-processed subset: J. Fredberg,
"Automated Control of Human-Robot Handovers using Data-driven STL Modeling of Human-Human
Handovers", KTH 2023, repository STLHandovers (MIT licence). Motion capture: OptiTrack,
Motive 3.0, 120 Hz; a baton with force/torque sensors at both ends.

Two source formats, one :class:`KthHandover` each, then one rosbag2 directory (docs/recordings.md)
named after the source (``P1_S1_handover_10`` for ``P1_S1_handover_10.csv``):

- **raw** handover folder (the data set's 30 CSV files, 800 samples at 120 Hz, no time column):
  ``<giver|taker>_<frame>_pose_saved.csv`` (``x,y,z,q0,q1,q2,q3``, quaternion x, y, z, w) and
  ``Wrench_<giver|taker|interaction>_saved.csv``. Each Motive skeleton frame's origin is its
  proximal joint and its x axis points along the segment (checked on the data: the ``RFArm``
  x axis is the unit vector from the ``RFArm`` origin to the ``RHand`` origin to 1e-6), so

  - ``shoulder`` = ``RUArm`` (the upper-arm frame: its origin is the glenohumeral joint,
    0.09 H beside the chest; ``RShoulder`` is the clavicle, whose origin is near the sternum),
  - ``elbow`` = ``RFArm`` (the forearm frame, origin at the elbow: ``|RFArm - RUArm|`` is the
    upper-arm length, 0.25-0.30 m),
  - ``hand`` = ``RHand`` (the hand frame, origin at the wrist: ``|RHand - RFArm|`` is the
    forearm length, 0.24-0.27 m). The processed files give this same point, so raw and
    processed recordings agree on what "the hand" is.

  **Held frames**: about one sample in ten repeats the previous one exactly, in every body
  frame at once (the tracker held the frame). They are dropped: each message is a real
  measurement, and the reader's derivatives see a 1/60 s gap instead of a zero velocity.
  **Exchange**: the grip forces are ``-Fz`` of the giver's and the taker's sensors; the
  exchange time is the taker's grip onset (the first time its grip force reaches
  :data:`GRIP_THRESHOLD_N` and stays there :data:`GRIP_HOLD_S`), the release time the giver's
  grip falling below it afterwards (the end of the transfer).

- **processed** CSV file (STLHandovers: 24 Hz, Kalman-filtered, trimmed to start when the giver's
  hand leaves its pick-up zone, padded to 81 rows): both right hands only, in the "c2c" frame
  (origin at the midpoint of the chests, x horizontal from the giver's chest to the taker's,
  z up) with **x and y divided by the chest-to-chest distance d** (z in metres). The padding
  (rows after the last non-zero velocity: held positions) is dropped. x and y are multiplied by
  ``processed_scale`` (default :data:`DEFAULT_PROCESSED_SCALE_M`, see there); z is raised by
  the mean chest height. Shoulders and elbows are placed from anthropometry
  (:func:`place_arm`): the chests at ``(-+d/2, 0, 0.70 H)``, the shoulder joint 0.107 H above,
  0.088 H to the right of and 0.025 H in front of the chest, the elbow where a two-link arm of
  Winter's proportions (upper arm 0.186 H, forearm 0.146 H) puts it with the elbow down and
  out. Statures H from the pair's metadata (``pairs/Pair<n>.txt``; participant 1 gives in odd
  sets, participant 2 in even sets) where known, :data:`DEFAULT_STATURE_M` otherwise.

**Frame** ``mocap`` of the contract (floor between the two people, x from giver to receiver,
z up): raw recordings are rotated about z and shifted so that the origin is the midpoint of the
two chests' floor projections and x the horizontal chest-to-chest direction, both averaged
over the first :data:`FRAME_AVERAGE_S` (the KTH world already has z up from the floor and the
giver at negative x; this removes the remaining yaw and offset). Processed files are in the
c2c frame already, lifted to the floor.

**Skeleton**: the giver's 32 Azure Kinect joints are built from the real motion (raw: hip, ab,
chest, neck, head, both clavicles, shoulders, elbows and wrists as recorded, the rest a standing
body of the same stature carried by them; processed: the placed right arm on a standing body)
and recorded through the project's Kinect model (:func:`~.sensors.sample_skeleton`: 30 Hz,
joint bias and noise, latency, tracking losses), with ``HAND_RIGHT`` at the recording's hand
point (so ``skeleton_adapter`` gives ``dmp_node`` the point ``evaluate`` uses as the goal).
"""

from __future__ import annotations

import json
import re
import shutil
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from dmp_handover.errors import RecordingError
from dmp_handover.recordings import contract
from dmp_handover.recordings.azure_kinect import JOINT_COUNT, JOINT_INDEX
from dmp_handover.recordings.human_model import (
    ANKLE_HEIGHT,
    CHIN_HEIGHT,
    FOOT_FORWARD,
    FOREARM,
    HEAD_CENTRE_HEIGHT,
    HIP_HALF_WIDTH,
    HIP_HEIGHT,
    KNEE_HEIGHT,
    NAVEL_HEIGHT,
    UPPER_ARM,
    rotation_to_quaternion,
)
from dmp_handover.recordings.reader import MarkerTrack, Recording
from dmp_handover.recordings.sensors import (
    CameraPose,
    KinectConfig,
    MarkerSamples,
    SkeletonSamples,
    sample_skeleton,
)

SOURCE = ("KTH handovers (Khanna, Björkman, Smith, RO-MAN 2023, "
          "doi:10.1109/RO-MAN57019.2023.10309537)")
PROCESSED_SOURCE = "STLHandovers pre-processing (Fredberg, KTH 2023)"
LICENCE = "MIT (LICENSE.handovers_dataset, LICENSE.STLHandovers)"
GENERATOR = "dmp_handover.recordings.kth"

#: Frame rate of the raw recordings (OptiTrack, Hz); the raw files have no time column.
RAW_RATE_HZ = 120.0

#: Default x, y scale of the processed files (m): the chest-to-chest distance d they were
#: divided by. The raw recordings' chests are 1.27, 1.37 and 1.28 m apart (1.18-1.36 m in the
#: data set's README), and the processed files' final hand gap (median 0.349 of d over the 566
#: files) against the raw files' 0.41-0.45 m gives d = 1.17-1.29 m: 1.25 m lies in both ranges.
#: One value for every pair: the files do not hold d, and the importer must not guess it per
#: pair from the same data it is evaluated on.
DEFAULT_PROCESSED_SCALE_M = 1.25

#: Stature when the pair's metadata is unknown (m): adult mean of both sexes.
DEFAULT_STATURE_M = 1.70

#: Motive ``chest`` frame origin height / stature: 0.685, 0.687, 0.709, 0.712 for the four
#: people of the raw recordings of pairs 1 and 2 (statures from their metadata).
CHEST_HEIGHT_FRACTION = 0.70

#: Shoulder joint (``RUArm`` origin) from the chest origin, in the person's frame
#: (forward, to the right, up), / stature: means over the same four people (0.017-0.034,
#: 0.081-0.093, 0.100-0.113).
SHOULDER_FROM_CHEST = (0.025, 0.088, 0.107)

#: Grip-force threshold (N) of the exchange: the sensors read 0-2 N unloaded, 20-37 N gripped.
GRIP_THRESHOLD_N = 5.0
#: The grip must stay above (or below, for the release) the threshold this long (s).
GRIP_HOLD_S = 0.1

#: The chests (frame) are averaged over the first this many seconds (s).
FRAME_AVERAGE_S = 0.2

#: Fewest real samples a handover must have (after held frames and padding are dropped).
MIN_SAMPLES = 12

BODY_FRAMES = ("RHand", "RFArm", "RUArm", "RShoulder", "LHand", "LFArm", "LUArm", "LShoulder",
               "chest", "neck", "head", "ab", "hip")  # fmt: skip
WRENCHES = ("giver", "taker", "interaction")
RAW_FILES = tuple(
    [f"{who}_{frame}_pose_saved.csv" for who in ("giver", "taker") for frame in BODY_FRAMES]
    + ["baton_pose_saved.csv"]
    + [f"Wrench_{w}_saved.csv" for w in WRENCHES]
)
POSE_COLUMNS = ("x", "y", "z", "q0", "q1", "q2", "q3")
WRENCH_COLUMNS = ("Fx", "Fy", "Fz", "Tx", "Ty", "Tz")
PROCESSED_COLUMNS = (
    "time",
    *(f"{q}{axis}_{who}_RHand" for who in ("taker", "giver") for q in ("", "d", "dd")
      for axis in "xyz"),
)
NAME_PATTERN = re.compile(r"P(?P<pair>\d+)_S(?P<set>\d+)_handover_(?P<number>\d+)")
EPOCH_NS = 1_700_000_000 * 1_000_000_000  # bags carry no wall-clock time

_SUBJECT = {"giver": "giver", "taker": "receiver"}  # KTH name -> contract name
_UP = np.array([0.0, 0.0, 1.0])
_IDENTITY_Q = np.array([0.0, 0.0, 0.0, 1.0])


@dataclass(frozen=True)
class KthHandover:
    """One imported handover in the contract's ``mocap`` frame (no ROS messages).

    Attributes
    ----------
    name : str
        The source's stem (``P1_S1_handover_10``).
    kind : str
        ``"raw"`` or ``"processed"``.
    t : ndarray, shape (N,)
        Sample times (s from the source's first sample), real samples only.
    markers : dict
        ``{(subject, segment): (positions (N, 3), quaternions xyzw (N, 4))}`` for the contract's
        subjects (``giver``, ``receiver``) and segments (shoulder, elbow, hand).
    giver_joints : ndarray, shape (N, 32, 3)
        The giver's Azure Kinect joints (metres, ``mocap``) at ``t``.
    giver_forward : ndarray, shape (3,)
        The giver's horizontal facing direction (``+x``).
    info : dict
        The ``/experiment/info`` content.
    """

    name: str
    kind: str
    t: NDArray
    markers: dict[tuple[str, str], tuple[NDArray, NDArray]]
    giver_joints: NDArray
    giver_forward: NDArray
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def exchange_time(self) -> float | None:
        """The grip-force exchange time (s), or None (processed files have no forces)."""
        value = self.info.get("exchange_time")
        return None if value is None else float(value)

    def recording(self) -> Recording:
        """The handover as a loaded :class:`~.reader.Recording` (the in-memory path: no bag).

        The same markers and info a written bag reads back as, without the skeleton.
        """
        markers = {
            key: MarkerTrack(
                topic=contract.mocap_topic(*key), t=self.t, position=p, orientation=q,
                log_t=self.t, frame_id=contract.MOCAP_FRAME,
            )
            for key, (p, q) in self.markers.items()
        }  # fmt: skip
        topics = {contract.mocap_topic(*key): contract.POSE_STAMPED for key in markers}
        return Recording(
            name=self.name, path=Path(self.info.get("source_path", self.name)), info=self.info,
            markers=markers, skeleton=None, start_time_ns=EPOCH_NS,
            duration=float(self.t[-1] - self.t[0]), topics=topics,
        )  # fmt: skip

    # the duck type sample_skeleton reads (a HandoverModel's end_time, skeleton, person)
    @property
    def end_time(self) -> float:
        """Time of the last sample (s)."""
        return float(self.t[-1])

    def skeleton(self, subject: str, t: NDArray) -> NDArray:
        """The giver's 32 joints interpolated at ``t`` (linearly), (F, 32, 3) in ``mocap``."""
        if subject != "giver":
            raise ValueError(f"subject: only the giver's skeleton is recorded, got {subject!r}")
        flat = self.giver_joints.reshape(len(self.t), -1)
        out = np.column_stack([np.interp(t, self.t, flat[:, k]) for k in range(flat.shape[1])])
        return out.reshape(len(t), JOINT_COUNT, 3)

    def person(self, subject: str) -> _Facing:
        """The giver's facing directions (what the Kinect model needs of a person)."""
        return _Facing(self.giver_forward)


@dataclass(frozen=True)
class _Facing:
    forward: NDArray

    @property
    def left(self) -> NDArray:
        return np.cross(_UP, self.forward)


# ------------------------------------------------------------------------- reading
def _error(path: Path, what: str) -> RecordingError:
    return RecordingError(f"KTH source {path}: {what}")


def _read_csv(path: Path, columns: Sequence[str]) -> NDArray:
    """A numeric CSV file with exactly ``columns`` as its header, as (rows, columns)."""
    if not path.is_file():
        raise _error(path, "no such file")
    try:
        with path.open(encoding="utf-8") as handle:
            header = handle.readline().strip().split(",")
            text = handle.read()
    except (OSError, UnicodeDecodeError) as err:
        raise _error(path, f"unreadable ({err})") from err
    if tuple(h.strip() for h in header) != tuple(columns):
        raise _error(path, f"expected the columns {','.join(columns)}, found {','.join(header)}")
    rows = [line for line in text.splitlines() if line.strip()]
    try:
        data = np.array([[float(v) for v in line.split(",")] for line in rows], dtype=float)
    except ValueError as err:
        raise _error(path, f"expected numbers in every column ({err})") from err
    if data.ndim != 2 or data.shape[0] < MIN_SAMPLES or data.shape[1] != len(columns):
        raise _error(
            path, f"expected at least {MIN_SAMPLES} rows of {len(columns)} numbers, got "
            f"{data.shape[0] if data.ndim == 2 else 0}"
        )  # fmt: skip
    if not np.all(np.isfinite(data)):
        raise _error(path, "expected finite numbers (found NaN or inf)")
    return data


def _name_fields(name: str) -> dict[str, int | None]:
    match = NAME_PATTERN.search(name)
    if match is None:
        return {"pair": None, "set": None, "handover": None}
    return {"pair": int(match["pair"]), "set": int(match["set"]),
            "handover": int(match["number"])}  # fmt: skip


def pair_statures(pairs_dir: Path | None, pair: int | None) -> tuple[float, float] | None:
    """``(participant 1, participant 2)`` statures (m) from ``pairs/Pair<n>.txt``, or None."""
    if pairs_dir is None or pair is None:
        return None
    path = Path(pairs_dir) / f"Pair{pair}.txt"
    if not path.is_file():
        return None
    heights = re.findall(r"Height\s+(\d+(?:\.\d+)?)\s*cm", path.read_text(encoding="utf-8"))
    if len(heights) != 2:
        return None
    return float(heights[0]) / 100.0, float(heights[1]) / 100.0


def _statures(fields: dict[str, int | None], pairs_dir: Path | None) -> tuple[float, float, str]:
    """``(giver, taker, where from)``: participant 1 gives in odd sets, 2 in even sets."""
    known = pair_statures(pairs_dir, fields["pair"])
    if known is None or fields["set"] is None:
        return DEFAULT_STATURE_M, DEFAULT_STATURE_M, "population mean (pair metadata unknown)"
    first, second = known
    giver, taker = (first, second) if fields["set"] % 2 == 1 else (second, first)
    return giver, taker, f"pairs/Pair{fields['pair']}.txt"


def _find_pairs_dir(source: Path) -> Path | None:
    for parent in list(source.resolve().parents)[:3]:
        if (parent / "pairs").is_dir():
            return parent / "pairs"
    return None


def _frame_of_chests(giver_chest: NDArray, taker_chest: NDArray) -> tuple[NDArray, NDArray]:
    """``(R, origin)`` with mocap = R (p - origin): x horizontal giver -> taker, z up."""
    mid = 0.5 * (giver_chest + taker_chest)
    axis = (taker_chest - giver_chest) * np.array([1.0, 1.0, 0.0])
    x = axis / np.linalg.norm(axis)
    y = np.cross(_UP, x)
    rotation = np.stack([x, y, _UP])  # rows: mocap axes in the source world
    return rotation, np.array([mid[0], mid[1], 0.0])


def _grip_times(t: NDArray, giver_force: NDArray, taker_force: NDArray) -> tuple[float, float]:
    """The taker's grip onset and the giver's release after it (s), from ``-Fz`` at ``t``."""

    def first_run(mask: NDArray, start: int) -> int | None:
        begin = None
        for k in range(start, mask.size):
            if not mask[k]:
                begin = None
                continue
            begin = k if begin is None else begin
            if t[k] - t[begin] >= GRIP_HOLD_S:
                return begin
        return None

    onset = first_run(taker_force >= GRIP_THRESHOLD_N, 0)
    if onset is None:
        raise ValueError("the taker's grip force never reaches the threshold")
    release = first_run(giver_force < GRIP_THRESHOLD_N, onset)
    return float(t[onset]), (float(t[release]) if release is not None else float("nan"))


def read_raw(folder: str | Path, pairs_dir: Path | None = None) -> KthHandover:
    """Read a raw handover folder (the data set's 30 CSV files) into the contract's frame.

    Raises
    ------
    RecordingError
        A missing file, wrong columns, non-numeric values, files of different lengths or too
        few real samples (the message names the file and what was expected).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise _error(folder, "expected a raw handover folder of the data set's 30 CSV files")
    missing = [f for f in RAW_FILES if not (folder / f).is_file()]
    if missing:
        raise _error(folder / missing[0],
                     f"missing ({len(missing)} of the {len(RAW_FILES)} raw CSV files absent)")
    poses = {
        (who, frame): _read_csv(folder / f"{who}_{frame}_pose_saved.csv", POSE_COLUMNS)
        for who in ("giver", "taker") for frame in BODY_FRAMES
    }  # fmt: skip
    forces = {w: _read_csv(folder / f"Wrench_{w}_saved.csv", WRENCH_COLUMNS) for w in WRENCHES}
    n = poses[("giver", "RHand")].shape[0]
    for (who, frame), data in poses.items():
        if data.shape[0] != n:
            raise _error(folder / f"{who}_{frame}_pose_saved.csv",
                         f"expected {n} rows like giver_RHand_pose_saved.csv, got {data.shape[0]}")
    for w, data in forces.items():
        if data.shape[0] != n:
            raise _error(folder / f"Wrench_{w}_saved.csv",
                         f"expected {n} rows like giver_RHand_pose_saved.csv, got {data.shape[0]}")
    stacked = np.stack([poses[k] for k in sorted(poses)], axis=1)  # (n, frames, 7)
    held = np.concatenate([[False], np.all(stacked[1:] == stacked[:-1], axis=(1, 2))])
    keep = ~held
    if int(keep.sum()) < MIN_SAMPLES:
        raise _error(folder, f"expected at least {MIN_SAMPLES} distinct samples")
    t_all = np.arange(n) / RAW_RATE_HZ
    t = t_all[keep]

    early = t_all <= FRAME_AVERAGE_S
    rotation, origin = _frame_of_chests(
        poses[("giver", "chest")][early, :3].mean(axis=0),
        poses[("taker", "chest")][early, :3].mean(axis=0),
    )
    turn = Rotation.from_matrix(rotation)

    def position(who: str, frame: str) -> NDArray:
        return (poses[(who, frame)][keep, :3] - origin) @ rotation.T

    def orientation(who: str, frame: str) -> NDArray:
        q = (turn * Rotation.from_quat(poses[(who, frame)][keep, 3:7])).as_quat()
        q[q[:, 3] < 0] *= -1.0
        return q

    markers = {}
    for who, subject in _SUBJECT.items():
        for segment, frame in (("shoulder", "RUArm"), ("elbow", "RFArm"), ("hand", "RHand")):
            markers[(subject, segment)] = (position(who, frame), orientation(who, frame))

    fields = _name_fields(folder.name)
    g_height, t_height, stature_from = _statures(fields, pairs_dir)
    if stature_from.startswith("population"):  # measured chest height instead
        g_height = float(np.median(position("giver", "chest")[:, 2])) / CHEST_HEIGHT_FRACTION
        t_height = float(np.median(position("taker", "chest")[:, 2])) / CHEST_HEIGHT_FRACTION
        stature_from = "chest height / 0.70"
    forward = np.array([1.0, 0.0, 0.0])
    recorded = {name: position("giver", frame) for name, frame in (
        ("PELVIS", "hip"), ("SPINE_NAVEL", "ab"), ("SPINE_CHEST", "chest"), ("NECK", "neck"),
        ("HEAD", "head"), ("CLAVICLE_RIGHT", "RShoulder"), ("CLAVICLE_LEFT", "LShoulder"),
        ("SHOULDER_RIGHT", "RUArm"), ("SHOULDER_LEFT", "LUArm"), ("ELBOW_RIGHT", "RFArm"),
        ("ELBOW_LEFT", "LFArm"), ("HAND_RIGHT", "RHand"), ("HAND_LEFT", "LHand"),
    )}  # fmt: skip
    joints = _skeleton(recorded, g_height, forward, len(t))
    try:
        exchange, release = _grip_times(t_all, -forces["giver"][:, 2], -forces["taker"][:, 2])
    except ValueError as err:
        raise _error(folder / "Wrench_taker_saved.csv", f"{err} ({GRIP_THRESHOLD_N} N)") from None
    chest_distance = float(np.linalg.norm(
        (poses[("taker", "chest")][early, :3] - poses[("giver", "chest")][early, :3]).mean(0)[:2]
    ))  # fmt: skip
    info = _info(
        folder.name, "raw", folder, fields, t,
        exchange_time=exchange,
        exchange_from="grip forces: the taker's grip onset (-Fz of Wrench_taker >= "
        f"{GRIP_THRESHOLD_N:g} N for {GRIP_HOLD_S:g} s)",
        release_time=release,
        extra={
            "held_frames_dropped": int(held.sum()),
            "raw_samples": int(n),
            "rate_hz": RAW_RATE_HZ,
            "chest_distance": chest_distance,
            "statures": {"giver": g_height, "receiver": t_height, "from": stature_from},
            "segments": {"shoulder": "RUArm", "elbow": "RFArm", "hand": "RHand"},
            "mocap_frame": "KTH world turned about z and shifted: origin at the midpoint of the "
            "chests' floor projections, x horizontal from the giver's chest to the taker's "
            f"(averaged over the first {FRAME_AVERAGE_S} s), z up",
        },
    )
    return KthHandover(folder.name, "raw", t, markers, joints, forward, info)


def place_arm(chest: NDArray, stature: float, forward: NDArray,
              hand: NDArray) -> tuple[NDArray, NDArray]:  # fmt: skip
    """Shoulder and elbow of a right arm from the chest, the stature and the hand (wrist).

    The shoulder joint is :data:`SHOULDER_FROM_CHEST` times the stature from the chest (in the
    person's forward / right / up axes). The elbow lies at the upper-arm length 0.186 H from the
    shoulder and the forearm length 0.146 H from the wrist (Winter 2009), on the circle of such
    points the one farthest down-back-outward (the natural elbow); when the hand is out of
    reach the arm is straight toward it.

    Parameters
    ----------
    chest : ndarray, shape (3,)
        Chest (Motive ``chest`` origin) in ``mocap``, m.
    stature : float
        Body height, m.
    forward : ndarray, shape (3,)
        The person's horizontal facing direction (unit).
    hand : ndarray, shape (N, 3)
        The wrist over time, m.

    Returns
    -------
    shoulder, elbow : ndarray, shape (N, 3)
    """
    right = np.cross(forward, _UP)
    f, r, u = SHOULDER_FROM_CHEST
    shoulder = chest + stature * (f * forward + r * right + u * _UP)
    l1, l2 = UPPER_ARM * stature, FOREARM * stature
    offset = hand - shoulder
    dist = np.maximum(np.linalg.norm(offset, axis=1), 1e-6)
    n = offset / dist[:, None]
    d = np.clip(dist, abs(l1 - l2) + 1e-6, l1 + l2)
    a = (l1**2 - l2**2 + d**2) / (2.0 * d)
    radius = np.sqrt(np.maximum(l1**2 - a**2, 0.0))
    reference = -_UP - 0.3 * forward + 0.6 * right
    reference = reference / np.linalg.norm(reference)
    ortho = reference - (n @ reference)[:, None] * n
    ortho /= np.maximum(np.linalg.norm(ortho, axis=1, keepdims=True), 1e-9)
    elbow = shoulder + a[:, None] * n + radius[:, None] * ortho
    return np.broadcast_to(shoulder, hand.shape).copy(), elbow


def _segment_quaternions(start: NDArray, end: NDArray, side: NDArray) -> NDArray:
    """Frames with x along start -> end and y as close to ``side`` as orthogonality allows."""
    x = end - start
    x /= np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-9)
    y = side - np.einsum("ij,ij->i", x, side)[:, None] * x
    y /= np.maximum(np.linalg.norm(y, axis=1, keepdims=True), 1e-9)
    return rotation_to_quaternion(np.stack([x, y, np.cross(x, y)], axis=2))


def read_processed(
    path: str | Path,
    *,
    processed_scale: float = DEFAULT_PROCESSED_SCALE_M,
    pairs_dir: Path | None = None,
) -> KthHandover:
    """Read a processed (STLHandovers) CSV file into the contract's frame.

    Parameters
    ----------
    path : path-like
        ``P<pair>_S<set>_handover_<n>.csv``.
    processed_scale : float
        The chest-to-chest distance d (m) the files' x and y are divided by.
    pairs_dir : Path, optional
        The data set's ``pairs/`` folder (statures).

    Raises
    ------
    RecordingError
        A missing file, wrong columns, non-numeric values, too few real rows.
    """
    path = Path(path)
    if not (np.isfinite(processed_scale) and 0.3 <= processed_scale <= 5.0):
        raise _error(path, f"processed_scale: expected 0.3-5 m, got {processed_scale}")
    data = _read_csv(path, PROCESSED_COLUMNS)
    col = {name: k for k, name in enumerate(PROCESSED_COLUMNS)}
    time = data[:, 0]
    if np.any(np.diff(time) <= 0):
        raise _error(path, "expected strictly increasing times in the 'time' column")
    velocity_columns = [col[f"d{a}_{w}_RHand"] for w in ("taker", "giver") for a in "xyz"]
    moving = np.flatnonzero(np.any(data[:, velocity_columns] != 0.0, axis=1))
    last = int(moving[-1]) if moving.size else data.shape[0] - 1
    rows = slice(0, last + 1)  # the padding (held positions, zero velocity) is not measured
    if last + 1 < MIN_SAMPLES:
        raise _error(path, f"expected at least {MIN_SAMPLES} rows before the padding, got "
                     f"{last + 1}")
    fields = _name_fields(path.stem)
    g_height, t_height, stature_from = _statures(fields, pairs_dir)
    chest_z = {"giver": CHEST_HEIGHT_FRACTION * g_height,
               "taker": CHEST_HEIGHT_FRACTION * t_height}  # fmt: skip
    lift = 0.5 * (chest_z["giver"] + chest_z["taker"])  # c2c origin: the chests' midpoint
    scale = np.array([processed_scale, processed_scale, 1.0])
    t = time[rows] - time[0]
    markers = {}
    hands = {}
    for who in _SUBJECT:
        xyz = data[rows][:, [col[f"{a}_{who}_RHand"] for a in "xyz"]] * scale
        hands[who] = xyz + np.array([0.0, 0.0, lift])
    joints = None
    for who, subject in _SUBJECT.items():
        sign = -1.0 if who == "giver" else 1.0
        forward = np.array([-sign, 0.0, 0.0])
        height = g_height if who == "giver" else t_height
        chest = np.array([0.5 * sign * processed_scale, 0.0, chest_z[who]])
        shoulder, elbow = place_arm(chest, height, forward, hands[who])
        left = np.cross(_UP, forward)
        upper_q = _segment_quaternions(shoulder, elbow, np.broadcast_to(left, shoulder.shape))
        fore_q = _segment_quaternions(elbow, hands[who], np.broadcast_to(left, elbow.shape))
        markers[(subject, "shoulder")] = (shoulder, upper_q)
        markers[(subject, "elbow")] = (elbow, fore_q)
        markers[(subject, "hand")] = (hands[who], fore_q)
        if who == "giver":
            recorded = {"SPINE_CHEST": np.tile(chest, (len(t), 1)), "SHOULDER_RIGHT": shoulder,
                        "ELBOW_RIGHT": elbow, "HAND_RIGHT": hands[who]}  # fmt: skip
            joints = _skeleton(recorded, height, forward, len(t))
    assert joints is not None
    info = _info(
        path.stem, "processed", path, fields, t, exchange_time=None, exchange_from=None,
        release_time=None,
        extra={
            "rate_hz": float(round(1.0 / float(np.median(np.diff(t))), 6)),
            "padding_rows_dropped": int(data.shape[0] - last - 1),
            "processed_scale_m": float(processed_scale),
            "chest_distance": float(processed_scale),
            "statures": {"giver": g_height, "receiver": t_height, "from": stature_from},
            "segments": {"hand": "RHand (recorded)", "shoulder": "placed from the chest: "
                         f"{SHOULDER_FROM_CHEST} x stature (forward, right, up)",
                         "elbow": "two-link arm, Winter's upper arm 0.186 H, forearm 0.146 H"},
            "mocap_frame": "the files' c2c frame with x, y times processed_scale_m and z raised "
            f"by the mean chest height ({CHEST_HEIGHT_FRACTION} x stature)",
        },
    )
    return KthHandover(path.stem, "processed", t, markers, joints, np.array([1.0, 0.0, 0.0]),
                       info)


def _standing_body(stature: float, forward: NDArray, chest: NDArray) -> dict[str, NDArray]:
    """A still standing body (Winter's proportions) whose chest is at ``chest``."""
    h = stature
    left = np.cross(_UP, forward)
    base = np.array([chest[0], chest[1], 0.0]) - 0.0 * forward
    head = base + HEAD_CENTRE_HEIGHT * h * _UP
    body = {
        "PELVIS": base + 0.55 * h * _UP,
        "SPINE_NAVEL": base + NAVEL_HEIGHT * h * _UP + 0.01 * h * forward,
        "SPINE_CHEST": chest,
        "NECK": base + CHIN_HEIGHT * h * _UP - 0.01 * h * forward,
        "HEAD": head,
        "NOSE": head + 0.055 * h * forward - 0.01 * h * _UP,
        "EYE_LEFT": head + 0.045 * h * forward + 0.005 * h * _UP + 0.018 * h * left,
        "EYE_RIGHT": head + 0.045 * h * forward + 0.005 * h * _UP - 0.018 * h * left,
        "EAR_LEFT": head - 0.005 * h * _UP + 0.045 * h * left,
        "EAR_RIGHT": head - 0.005 * h * _UP - 0.045 * h * left,
        "CLAVICLE_LEFT": base + 0.80 * h * _UP + 0.05 * h * left,
        "CLAVICLE_RIGHT": base + 0.80 * h * _UP - 0.05 * h * left,
        "SHOULDER_LEFT": chest + h * (0.02 * forward + 0.088 * left + 0.107 * _UP),
    }
    body["ELBOW_LEFT"] = body["SHOULDER_LEFT"] + UPPER_ARM * h * (-_UP)
    body["WRIST_LEFT"] = body["ELBOW_LEFT"] + FOREARM * h * (-_UP)
    for side, sign in (("LEFT", 1.0), ("RIGHT", -1.0)):
        lateral = sign * HIP_HALF_WIDTH * h * left
        body[f"HIP_{side}"] = base + HIP_HEIGHT * h * _UP + lateral
        body[f"KNEE_{side}"] = base + KNEE_HEIGHT * h * _UP + lateral + 0.01 * h * forward
        ankle = base + ANKLE_HEIGHT * h * _UP + lateral - 0.01 * h * forward
        body[f"ANKLE_{side}"] = ankle
        body[f"FOOT_{side}"] = ankle + FOOT_FORWARD * h * forward - 0.025 * h * _UP
    return body


def _skeleton(recorded: dict[str, NDArray], stature: float, forward: NDArray,
              n: int) -> NDArray:  # fmt: skip
    """The 32 Kinect joints over ``n`` samples: recorded joints as given, the rest standing.

    Joints of the head and trunk that were not recorded move with the recorded chest (or head);
    the hand's wrist, tip and thumb are placed along the forearm from the recorded hand point,
    which is ``HAND_RIGHT`` itself.
    """
    chest = recorded["SPINE_CHEST"]
    body = _standing_body(stature, forward, chest[0])
    joints = np.zeros((n, JOINT_COUNT, 3))
    shift_chest = chest - chest[0]
    head_shift = recorded["HEAD"] - body["HEAD"] if "HEAD" in recorded else shift_chest
    for name, point in body.items():
        moved = head_shift if name in ("NOSE", "EYE_LEFT", "EYE_RIGHT", "EAR_LEFT", "EAR_RIGHT") \
            else (shift_chest if not name.startswith(("HIP", "KNEE", "ANKLE", "FOOT")) else 0.0)
        joints[:, JOINT_INDEX[name]] = point + moved
    for name, track in recorded.items():
        joints[:, JOINT_INDEX[name]] = track
    for side in ("RIGHT", "LEFT"):
        hand_name = f"HAND_{side}"
        if hand_name not in recorded:
            hand = joints[:, JOINT_INDEX[f"WRIST_{side}"]]
            joints[:, JOINT_INDEX[hand_name]] = hand
        hand = joints[:, JOINT_INDEX[hand_name]]
        fore = hand - joints[:, JOINT_INDEX[f"ELBOW_{side}"]]
        fore /= np.maximum(np.linalg.norm(fore, axis=1, keepdims=True), 1e-9)
        joints[:, JOINT_INDEX[f"WRIST_{side}"]] = hand - 0.02 * stature * fore
        joints[:, JOINT_INDEX[f"HANDTIP_{side}"]] = hand + 0.08 * stature * fore
        thumb = hand + 0.04 * stature * fore + 0.02 * stature * _UP
        joints[:, JOINT_INDEX[f"THUMB_{side}"]] = thumb
    return joints


def _info(name: str, kind: str, source: Path, fields: dict, t: NDArray, *,
          exchange_time: float | None, exchange_from: str | None, release_time: float | None,
          extra: dict[str, Any]) -> dict[str, Any]:  # fmt: skip
    camera = CameraPose()
    info: dict[str, Any] = {
        "sequence": name,
        "role": "test",
        "real": True,
        "kind": kind,
        "source": SOURCE if kind == "raw" else f"{SOURCE}; {PROCESSED_SOURCE}",
        "source_file": source.name,
        "licence": LICENCE,
        "pair": fields["pair"],
        "set": fields["set"],
        "handover": fields["handover"],
        "exchange_time": exchange_time,
        "exchange_from": exchange_from,
        "transfer_end_time": release_time,
        "end_time": float(t[-1]),
        "camera_in_mocap": {"position": list(camera.position),
                            "orientation": camera.quaternion.tolist()},
        "generator": GENERATOR,
        "units": "m, s; times in seconds since the first message",
        **extra,
    }
    return _rounded(info)


def _rounded(value: Any, digits: int = 6) -> Any:
    if isinstance(value, float | np.floating):
        value = float(value)
        return None if not np.isfinite(value) else round(value, digits)
    if isinstance(value, dict):
        return {k: _rounded(v, digits) for k, v in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [_rounded(v, digits) for v in list(value)]
    return value


def read_source(
    source: str | Path,
    *,
    processed_scale: float = DEFAULT_PROCESSED_SCALE_M,
    pairs_dir: Path | None = None,
) -> KthHandover:
    """A raw handover folder or a processed CSV file, by what it is (see the module docs).

    ``pairs_dir`` defaults to a ``pairs/`` folder next to the source's folder or its parent.

    Raises
    ------
    RecordingError
        Not a folder or a ``.csv`` file, or a bad source (the message names the file).
    """
    source = Path(source)
    pairs = pairs_dir if pairs_dir is not None else _find_pairs_dir(source)
    if source.is_dir():
        return read_raw(source, pairs_dir=pairs)
    if source.suffix.lower() == ".csv":
        return read_processed(source, processed_scale=processed_scale, pairs_dir=pairs)
    if not source.exists():
        raise _error(source, "no such file or directory")
    raise _error(source, "expected a raw handover folder or a processed .csv file")


def is_kth_source(path: str | Path) -> bool:
    """Whether ``path`` looks like a KTH source (a ``.csv`` file or a raw handover folder)."""
    path = Path(path)
    if path.suffix.lower() == ".csv":
        return True
    return path.is_dir() and (path / "giver_RHand_pose_saved.csv").is_file()


# ------------------------------------------------------------------------- writing
def _marker_samples(handover: KthHandover) -> list[MarkerSamples]:
    zeros = np.zeros_like(handover.t)
    return [
        MarkerSamples(contract.mocap_topic(subject, segment), handover.t, zeros,
                      *handover.markers[(subject, segment)])
        for subject in contract.SUBJECTS for segment in contract.SEGMENTS
    ]  # fmt: skip


def record_skeleton(handover: KthHandover, seed: int = 0,
                    kinect: KinectConfig | None = None) -> SkeletonSamples:  # fmt: skip
    """The giver's skeleton as the project's Kinect model records it (reproducible by seed)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, *handover.name.encode()]))
    return sample_skeleton(handover, CameraPose(), kinect or KinectConfig(), rng)  # type: ignore[arg-type]


def write_handover(handover: KthHandover, path: str | Path, *, seed: int = 0) -> Path:
    """Write a handover as a rosbag2 bag (MCAP, zstd) of the contract, with its skeleton."""
    from dmp_handover.recordings.synthesis import write_messages

    skeleton = record_skeleton(handover, seed)
    return write_messages(
        Path(path), json.dumps(handover.info, sort_keys=True), _marker_samples(handover),
        skeleton, EPOCH_NS, {"generator": GENERATOR, "sequence": handover.name},
    )  # fmt: skip


def import_kth(
    sources: Sequence[str | Path],
    out_dir: str | Path,
    *,
    processed_scale: float = DEFAULT_PROCESSED_SCALE_M,
    pairs_dir: Path | None = None,
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
) -> list[Path]:
    """``dmp-handover import-kth``: one bag per source in ``out_dir``, named after the source.

    Every source is read (and checked) before anything is written; an existing bag of the same
    name is replaced.

    Returns
    -------
    list of Path
        The bag directories, in the order of ``sources``.

    Raises
    ------
    RecordingError
        A bad source (names it), or a target that exists and is not a bag.
    """
    report = progress if progress is not None else (lambda line: print(line, file=sys.stderr))
    if not sources:
        raise RecordingError("sources: expected at least one raw folder or processed CSV file")
    handovers = [read_source(s, processed_scale=processed_scale, pairs_dir=pairs_dir)
                 for s in sources]  # fmt: skip
    names = [h.name for h in handovers]
    if len(set(names)) != len(names):
        raise RecordingError(f"sources: two sources have the same name ({sorted(names)})")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for k, handover in enumerate(handovers, start=1):
        target = out / handover.name
        if target.exists():
            if not (target / "metadata.yaml").exists():
                raise RecordingError(f"recording {target}: exists and is not a rosbag2 bag")
            shutil.rmtree(target)
        write_handover(handover, target, seed=seed)
        paths.append(target)
        report(f"import-kth: {k}/{len(handovers)} {target}")
    return paths


def write_index(out_dir: str | Path, paths: Sequence[Path], demonstration: str) -> Path:
    """Write ``index.json`` of imported bags (``import-kth --index DEMO``), marked real.

    The same layout as ``make-bags``'s index (:func:`~.reader.read_bag_index`,
    :func:`~.reader.bundled_recordings` read it), with ``"real": true`` and each handover's
    source, pair, set, exchange time (grip forces, or None) and duration.

    Raises
    ------
    RecordingError
        ``demonstration`` is not one of the bags.
    """
    from dmp_handover.recordings.reader import INDEX_FILE, load_recording

    out = Path(out_dir)
    sequences = []
    for path in paths:
        info = load_recording(path, required=(), skeleton=False, cache=False).info or {}
        sequences.append({
            "name": path.name, "path": path.name,
            "role": "demonstration" if path.name == demonstration else "test",
            "real": True, "kind": info.get("kind"), "source_file": info.get("source_file"),
            "pair": info.get("pair"), "set": info.get("set"),
            "exchange_time": info.get("exchange_time"), "duration": info.get("end_time"),
        })  # fmt: skip
    if demonstration not in [s["name"] for s in sequences]:
        raise RecordingError(f"--index {demonstration}: not one of the imported bags")
    index = {"generator": GENERATOR, "real": True, "source": SOURCE, "licence": LICENCE,
             "demonstration": demonstration, "sequences": sequences}  # fmt: skip
    target = out / INDEX_FILE
    target.write_text(json.dumps(index, indent=2) + "\n", encoding="utf-8")
    return target


__all__ = [
    "DEFAULT_PROCESSED_SCALE_M",
    "KthHandover",
    "import_kth",
    "is_kth_source",
    "place_arm",
    "read_processed",
    "read_raw",
    "read_source",
    "record_skeleton",
    "write_handover",
    "write_index",
]

