"""Loading a handover recording that follows docs/recordings.md into numpy arrays.

:func:`load_recording` reads any rosbag2 bag of the contract (written by this project or not,
MCAP or sqlite3) and returns a :class:`Recording`: one :class:`MarkerTrack` per motion-capture
marker, the Kinect-like skeleton as a :class:`SkeletonTrack`, and the ``/experiment/info``
dictionary.

Reading: bags whose types are ROS 2 Jazzy's are read with ``rosbags.rosbag2.Reader`` and the
shared Jazzy typestore (mocap poses decoded vectorised), others with ``rosbags``' ``AnyReader``
and the bag's own definitions; what was decoded is kept in an on-disk cache
(:mod:`dmp_handover.recordings.cache`) and loaded from there while the bag is unchanged.

Time base: every ``t`` array is in seconds since the log time of the bag's first message, taken
from the messages' ``header.stamp`` (the capture time), so a sensor's latency shows as
``log_t > t``. A marker that was not seen is a missing sample (gaps stay gaps, nothing is
interpolated or filled with NaN).
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReaderError
from rosbags.interfaces import MessageDefinitionFormat
from rosbags.rosbag2 import Reader as Rosbag2Reader
from rosbags.rosbag2 import ReaderError
from rosbags.serde import SerdeError
from rosbags.typesys import TypesysError

from dmp_handover.errors import RecordingError
from dmp_handover.recordings import cache as _cache
from dmp_handover.recordings import contract
from dmp_handover.recordings.azure_kinect import JOINT_COUNT, JOINT_INDEX, split_marker_id
from dmp_handover.recordings.bag import jazzy_typestore, open_bag

INDEX_FILE = "index.json"


@dataclass(frozen=True, eq=False)
class MarkerTrack:
    """One motion-capture marker: time-stamped positions and orientations.

    Attributes
    ----------
    topic : str
        The bag topic, ``/mocap/<subject>/<segment>``.
    t : ndarray, shape (N,)
        Capture time (``header.stamp``), seconds since the bag's first message; strictly
        increasing.
    position : ndarray, shape (N, 3)
        Metres in ``frame_id``.
    orientation : ndarray, shape (N, 4)
        Unit quaternions ``(x, y, z, w)`` of the segment.
    log_t : ndarray, shape (N,)
        Log (receive) time of each sample, same time base as ``t``.
    frame_id : str
        ``header.frame_id`` (``mocap``).
    """

    topic: str
    t: np.ndarray
    position: np.ndarray
    orientation: np.ndarray
    log_t: np.ndarray
    frame_id: str = contract.MOCAP_FRAME

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def interpolate(self, times: np.ndarray | float) -> np.ndarray:
        """Positions linearly interpolated at ``times`` (within ``[t[0], t[-1]]``).

        Parameters
        ----------
        times : float or array of shape (M,)
            Seconds, same time base as ``t``.

        Returns
        -------
        ndarray, shape (3,) or (M, 3)

        Raises
        ------
        ValueError
            A time outside the recorded span, or fewer than one sample.
        """
        query = np.asarray(times, dtype=float)
        if len(self) == 0:
            raise ValueError(f"times: track {self.topic} has no samples")
        if np.any(~np.isfinite(query)) or np.any(query < self.t[0]) or np.any(query > self.t[-1]):
            raise ValueError(
                f"times: outside the span [{self.t[0]:.3f}, {self.t[-1]:.3f}] s of {self.topic}"
            )
        flat = np.atleast_1d(query)
        out = np.stack([np.interp(flat, self.t, self.position[:, k]) for k in range(3)], axis=1)
        return out[0] if query.ndim == 0 else out


@dataclass(frozen=True, eq=False)
class SkeletonTrack:
    """The Kinect-like skeleton (``/body_tracking_data``): joint positions per frame and body.

    Attributes
    ----------
    t : ndarray, shape (F,)
        Capture time of each frame (``header.stamp`` of its markers), seconds since the bag's
        first message. A frame without any body carries no stamp: its time is its log time minus
        the median latency of the other frames.
    log_t : ndarray, shape (F,)
        Log (receive) time of each frame.
    bodies : tuple of dict
        Per frame, ``{body_id: positions (32, 3)}`` in metres in ``frame_id``, joints in the Azure
        Kinect order; a joint that was not tracked in that frame is NaN. An empty dict is a frame
        without any tracked body.
    frame_id : str
        ``depth_camera_link`` (possibly with a tf prefix).
    """

    topic: str
    t: np.ndarray
    log_t: np.ndarray
    bodies: tuple[dict[int, np.ndarray], ...]
    frame_id: str = contract.CAMERA_FRAME

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def body_ids(self) -> tuple[int, ...]:
        """Every body id seen, sorted."""
        return tuple(sorted({body for frame in self.bodies for body in frame}))

    def joint(self, joint: int | str, body_id: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The frames where one joint was tracked: ``(t (M,), positions (M, 3))``.

        Parameters
        ----------
        joint : int or str
            Azure Kinect joint index (e.g. 15) or name (e.g. ``"HAND_RIGHT"``).
        body_id : int, optional
            Only this body. None: any body, frames holding several bodies raise.

        Raises
        ------
        ValueError
            Unknown joint, or several bodies in a frame while ``body_id`` is None.
        """
        index = JOINT_INDEX.get(joint) if isinstance(joint, str) else int(joint)
        if index is None or not 0 <= index < JOINT_COUNT:
            raise ValueError(f"joint: expected an Azure Kinect joint index or name, got {joint!r}")
        times: list[float] = []
        points: list[np.ndarray] = []
        for time, frame in zip(self.t, self.bodies, strict=True):
            if body_id is None:
                if len(frame) > 1:
                    raise ValueError(
                        f"body_id: frame at {time:.3f} s holds bodies {sorted(frame)}; choose one"
                    )
                candidates = list(frame.values())
            else:
                candidates = [frame[body_id]] if body_id in frame else []
            for positions in candidates:
                if np.all(np.isfinite(positions[index])):
                    times.append(float(time))
                    points.append(positions[index])
        return np.asarray(times, dtype=float), np.asarray(points, dtype=float).reshape(-1, 3)


@dataclass(frozen=True, eq=False)
class Recording:
    """A loaded handover recording (docs/recordings.md).

    Attributes
    ----------
    name : str
        ``info["sequence"]`` when present, else the bag's file name.
    path : Path
        The bag.
    info : dict or None
        The JSON of ``/experiment/info``.
    markers : dict
        ``{(subject, segment): MarkerTrack}`` for every ``/mocap/<subject>/<segment>`` topic.
    skeleton : SkeletonTrack or None
        ``/body_tracking_data`` when present (and loaded).
    start_time_ns : int
        Log time of the bag's first message, the origin of every ``t``.
    duration : float
        Seconds from the first to the last message (log time).
    topics : dict
        Every topic of the bag and its ROS type name.
    """

    name: str
    path: Path
    info: dict[str, Any] | None
    markers: dict[tuple[str, str], MarkerTrack]
    skeleton: SkeletonTrack | None
    start_time_ns: int
    duration: float
    topics: dict[str, str] = field(default_factory=dict)

    def marker(self, subject: str, segment: str) -> MarkerTrack:
        """The track of ``/mocap/<subject>/<segment>``.

        Raises
        ------
        RecordingError
            The bag has no such topic (the message names bag and topic).
        """
        try:
            return self.markers[(subject, segment)]
        except KeyError:
            topic = contract.mocap_topic(subject, segment)
            raise RecordingError(f"recording {self.path}, topic {topic}: not in the bag") from None

    @property
    def exchange_time(self) -> float | None:
        """``info["exchange_time"]``: seconds since the first message when the hands meet."""
        if self.info is None or self.info.get("exchange_time") is None:
            return None
        return float(self.info["exchange_time"])

    @property
    def camera_in_mocap(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``(position (3,), quaternion xyzw (4,))`` of ``depth_camera_link`` in ``mocap``."""
        if self.info is None or self.info.get("camera_in_mocap") is None:
            return None
        pose = self.info["camera_in_mocap"]
        return (
            np.asarray(pose["position"], dtype=float),
            np.asarray(pose["orientation"], dtype=float),
        )


def _error(path: Path, topic: str | None, what: str) -> RecordingError:
    where = f"recording {path}" if topic is None else f"recording {path}, topic {topic}"
    return RecordingError(f"{where}: {what}")


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


@dataclass(frozen=True)
class _Poses:
    """The samples of one mocap topic as arrays, in log order (before any check)."""

    log_ns: np.ndarray  # (N,) int64
    stamp_ns: np.ndarray  # (N,) int64
    frames: set[str]  # every header.frame_id seen
    position: np.ndarray  # (N, 3)
    orientation: np.ndarray  # (N, 4)


def _poses_of_messages(samples: list[tuple[int, Any]]) -> _Poses:
    """:class:`_Poses` of deserialised ``geometry_msgs/msg/PoseStamped`` messages."""
    return _Poses(
        log_ns=np.array([log for log, _ in samples], dtype=np.int64),
        stamp_ns=np.array([_stamp_ns(msg.header) for _, msg in samples], dtype=np.int64),
        frames={msg.header.frame_id for _, msg in samples},
        position=np.array(
            [(m.pose.position.x, m.pose.position.y, m.pose.position.z) for _, m in samples],
            dtype=float,
        ).reshape(-1, 3),
        orientation=np.array(
            [
                (
                    m.pose.orientation.x,
                    m.pose.orientation.y,
                    m.pose.orientation.z,
                    m.pose.orientation.w,
                )
                for _, m in samples
            ],
            dtype=float,
        ).reshape(-1, 4),
    )


def _poses_of_cdr(log_ns: list[int], blobs: list[bytes]) -> _Poses | None:
    """:class:`_Poses` of raw little-endian CDR ``PoseStamped`` messages, all at once.

    The Jazzy layout (after the 4-byte encapsulation header ``00 01``): ``stamp.sec`` int32 at
    0, ``stamp.nanosec`` uint32 at 4, ``frame_id`` as a uint32 length (terminator included) at
    8 and its bytes, then the pose's 7 float64 from the next multiple of 8. Vectorised when
    every message has the same size and ``frame_id`` length (one recorder, one frame); None
    whenever the bytes are anything else, or anything the rosbags deserialiser would reject
    (then the messages are deserialised one by one, with its errors). The values are those
    of the deserialiser, bit for bit.
    """
    size = len(blobs[0]) if blobs else 0
    if size < 16 or any(len(blob) != size for blob in blobs):
        return None
    raw = np.frombuffer(b"".join(blobs), dtype=np.uint8).reshape(len(blobs), size)
    if np.any(raw[:, 0] != 0) or np.any(raw[:, 1] != 1):  # not CDR little endian
        return None
    lengths = np.ascontiguousarray(raw[:, 12:16]).view("<u4").ravel()
    length = int(lengths[0])
    string_end = 16 + length
    pose_at = 4 + ((string_end - 4 + 7) & -8)
    end = pose_at + 7 * 8
    if length < 1 or np.any(lengths != length) or not end <= size <= end + 3:
        return None
    if np.any(raw[:, string_end - 1] != 0):  # the string terminator
        return None
    try:
        frames = {
            bytes(name).decode() for name in {bytes(row) for row in raw[:, 16 : string_end - 1]}
        }
    except UnicodeDecodeError:
        return None
    sec = np.ascontiguousarray(raw[:, 4:8]).view("<i4").ravel().astype(np.int64)
    nanosec = np.ascontiguousarray(raw[:, 8:12]).view("<u4").ravel().astype(np.int64)
    values = np.ascontiguousarray(raw[:, pose_at:end]).view("<f8").astype(np.float64)
    return _Poses(
        log_ns=np.asarray(log_ns, dtype=np.int64),
        stamp_ns=sec * 1_000_000_000 + nanosec,
        frames=frames,
        position=np.ascontiguousarray(values[:, :3]),
        orientation=np.ascontiguousarray(values[:, 3:]),
    )


def _marker_track(path: Path, topic: str, poses: _Poses, start_ns: int) -> MarkerTrack:
    log_ns, stamp_ns = poses.log_ns, poses.stamp_ns
    position, orientation = poses.position, poses.orientation
    if poses.frames != {contract.MOCAP_FRAME}:
        found = ", ".join(repr(f) for f in sorted(poses.frames))
        raise _error(path, topic, f"expected header.frame_id 'mocap', found {found}")
    if np.all(
        stamp_ns == 0
    ):  # a recorder that leaves header.stamp unset: the log time is all we have
        stamp_ns = log_ns.copy()
    valid = np.all(np.isfinite(position), axis=1)  # a NaN pose is a missing sample
    order = np.argsort(stamp_ns[valid], kind="stable")
    stamp_ns, log_ns = stamp_ns[valid][order], log_ns[valid][order]
    position, orientation = position[valid][order], orientation[valid][order]
    keep = np.concatenate(([True], np.diff(stamp_ns) > 0))  # duplicated stamps: keep the first
    if not np.any(valid):
        raise _error(path, topic, "no valid (finite) pose")
    return MarkerTrack(
        topic=topic,
        t=(stamp_ns[keep] - start_ns) / 1e9,
        position=position[keep],
        orientation=orientation[keep],
        log_t=(log_ns[keep] - start_ns) / 1e9,
        frame_id=contract.MOCAP_FRAME,
    )


def _skeleton_track(path: Path, samples: list[tuple[int, Any]], start_ns: int) -> SkeletonTrack:
    topic = contract.SKELETON_TOPIC
    log_ns: list[int] = []
    stamps: list[int | None] = []
    frames: list[dict[int, np.ndarray]] = []
    frame_ids: set[str] = set()
    for log, msg in samples:
        bodies: dict[int, np.ndarray] = {}
        stamp: int | None = None
        for marker in msg.markers:
            if marker.action != 0:  # DELETE / DELETEALL carry no joint
                continue
            body, joint = split_marker_id(marker.id)
            if not 0 <= joint < JOINT_COUNT:
                continue
            point = (marker.pose.position.x, marker.pose.position.y, marker.pose.position.z)
            if not all(math.isfinite(v) for v in point):
                continue
            frame_ids.add(marker.header.frame_id)
            if stamp is None:
                stamp = _stamp_ns(marker.header)
            positions = bodies.get(body)
            if positions is None:
                positions = bodies[body] = np.full((JOINT_COUNT, 3), np.nan)
            positions[joint] = point
        log_ns.append(int(log))
        stamps.append(stamp)
        frames.append(bodies)
    bad = sorted(f for f in frame_ids if not f.endswith(contract.CAMERA_FRAME))
    if bad:
        raise _error(path, topic, f"expected frame_id 'depth_camera_link', found {bad[0]!r}")
    logs = np.asarray(log_ns, dtype=np.int64)
    known = np.array([s is not None for s in stamps], dtype=bool)
    stamp_ns = np.array([s if s is not None else 0 for s in stamps], dtype=np.int64)
    latency = int(np.median(logs[known] - stamp_ns[known])) if np.any(known) else 0
    stamp_ns[~known] = logs[~known] - latency
    # frames in capture order; a frame without a stamp keeps its place among its neighbours
    order = np.argsort(np.where(known, stamp_ns, logs - latency), kind="stable")
    stamp_ns, logs, known = stamp_ns[order], logs[order], known[order]
    for i in np.nonzero(~known)[0]:
        before = stamp_ns[:i][known[:i]]
        after = stamp_ns[i + 1 :][known[i + 1 :]]
        low = before[-1] if before.size else stamp_ns[i]
        high = after[0] if after.size else stamp_ns[i]
        stamp_ns[i] = min(max(stamp_ns[i], low), max(low, high))
    return SkeletonTrack(
        topic=topic,
        t=(stamp_ns - start_ns) / 1e9,
        log_t=(logs - start_ns) / 1e9,
        bodies=tuple(frames[i] for i in order),
        frame_id=sorted(frame_ids)[0] if frame_ids else contract.CAMERA_FRAME,
    )


def _parse_info(path: Path, text: str) -> dict[str, Any]:
    topic = contract.INFO_TOPIC
    try:
        info = json.loads(text)
    except json.JSONDecodeError as err:
        raise _error(path, topic, f"not JSON ({err})") from err
    if not isinstance(info, dict):
        raise _error(path, topic, f"expected a JSON object, got {type(info).__name__}")
    exchange = info.get("exchange_time")
    if exchange is not None and (
        isinstance(exchange, bool)
        or not isinstance(exchange, int | float)
        or not math.isfinite(exchange)
    ):
        raise _error(path, topic, f"exchange_time: expected seconds, got {exchange!r}")
    camera = info.get("camera_in_mocap")
    if camera is not None:
        try:
            position = np.asarray(camera["position"], dtype=float)
            orientation = np.asarray(camera["orientation"], dtype=float)
        except (KeyError, TypeError, ValueError) as err:
            raise _error(
                path,
                topic,
                "camera_in_mocap: expected {'position': [x, y, z], 'orientation': "
                "[qx, qy, qz, qw]}",
            ) from err
        if (
            position.shape != (3,)
            or orientation.shape != (4,)
            or not np.all(np.isfinite(position))
            or not np.all(np.isfinite(orientation))
            or abs(np.linalg.norm(orientation) - 1.0) > 1e-3
        ):
            raise _error(
                path, topic, "camera_in_mocap: expected a 3-vector position and a unit quaternion"
            )
    return info


@dataclass(frozen=True)
class _Decoded:
    """What :func:`load_recording` decodes from a bag (or finds in the cache)."""

    topics: dict[str, str]
    start_ns: int
    end_ns: int
    info_text: str | None
    info: dict[str, Any] | None
    markers: dict[tuple[str, str], MarkerTrack]
    skeleton: SkeletonTrack | None


@functools.cache
def _jazzy_hash(msgtype: str) -> str | None:
    store = jazzy_typestore()
    return store.hash_rihs01(msgtype) if msgtype in store.types else None


@functools.cache
def _jazzy_msgdef(msgtype: str) -> str:
    return jazzy_typestore().generate_msgdef(msgtype, ros_version=2)[0]


def _jazzy_decodes(connections: list[Any]) -> bool:
    """Whether the Jazzy typestore decodes every connection as ``AnyReader`` would.

    ``AnyReader`` builds its types from the definitions stored in the bag (checked against
    the stored type hashes), or takes the Jazzy ones when the bag stores none. The shared Jazzy
    typestore gives the same messages when each type's hash is Jazzy's, or (no hash) its
    ``.msg`` definition is Jazzy's word for word, or the bag stores no definition at all.
    Anything else (another distribution's types, a custom type, IDL without a hash) is read
    through ``AnyReader``.
    """
    stores_definitions = any(c.msgdef.format != MessageDefinitionFormat.NONE for c in connections)
    for conn in connections:
        have = _jazzy_hash(conn.msgtype)
        if have is None:
            return False
        if conn.msgdef.format == MessageDefinitionFormat.NONE and stores_definitions:
            return False
        if conn.digest:
            if conn.digest != have:
                return False
        elif conn.msgdef.format == MessageDefinitionFormat.MSG:
            if conn.msgdef.data != _jazzy_msgdef(conn.msgtype):
                return False
        elif conn.msgdef.format != MessageDefinitionFormat.NONE:
            return False
    return True


def _jazzy_deserialize(data: bytes, msgtype: str) -> Any:
    """``AnyReader.deserialize`` with the Jazzy typestore (the same errors)."""
    try:
        return jazzy_typestore().deserialize_cdr(data, msgtype)
    except SerdeError as err:
        raise AnyReaderError(*err.args) from None


def _read_bag(path: Path, required: Collection[tuple[str, str]], skeleton: bool) -> _Decoded:
    """Decode a bag: ``rosbags.rosbag2.Reader`` and the Jazzy types, else ``AnyReader``.

    Raises every :class:`RecordingError` of :func:`load_recording` but for the cached path.
    """
    if path.suffix != ".bag":  # a ROS 1 bag only AnyReader reads
        try:
            reader = Rosbag2Reader(path)
            reader.open()
        except (ReaderError, TypesysError, FileNotFoundError, OSError, KeyError) as err:
            raise _error(path, None, f"not a readable rosbag2 bag ({err})") from err
        except Exception as err:
            raise _error(path, None, f"corrupt bag ({type(err).__name__}: {err})") from err
        try:
            if _jazzy_decodes(reader.connections):
                return _collect(path, reader, required, skeleton, _jazzy_deserialize, True)
        finally:
            reader.close()
    with open_bag(path) as any_reader:
        return _collect(path, any_reader, required, skeleton, any_reader.deserialize, False)


def _deserialize_in_order(
    path: Path, messages: list[tuple[str, str, int, bytes]], deserialize: Any
) -> list[tuple[str, int, Any]]:
    """``(topic, log_ns, message)`` of raw messages in their order; the first failure names
    its topic."""
    out = []
    for topic, msgtype, log, data in messages:
        try:
            out.append((topic, log, deserialize(data, msgtype)))
        except Exception as err:  # CDR errors surface as assorted types
            raise _error(path, topic, f"corrupt data ({type(err).__name__}: {err})") from err
    return out


def _collect(
    path: Path,
    reader: Any,
    required: Collection[tuple[str, str]],
    skeleton: bool,
    deserialize: Any,
    jazzy: bool,
) -> _Decoded:
    """The checks and the decoding of :func:`load_recording` on an open reader.

    ``reader`` is an open ``AnyReader`` or ``rosbags.rosbag2.Reader`` (the same interface);
    ``jazzy`` says its messages have the Jazzy layout, so the poses are decoded vectorised.
    """
    topics: dict[str, str] = {}
    for conn in reader.connections:
        topics.setdefault(conn.topic, conn.msgtype)
        expected = contract.expected_type(conn.topic)
        if expected is not None and conn.msgtype != expected:
            raise _error(path, conn.topic, f"expected type {expected}, found {conn.msgtype}")
    if reader.message_count == 0:
        raise _error(path, None, "contains no messages")
    for subject, segment in required:
        topic = contract.mocap_topic(subject, segment)
        if topic not in topics:
            raise _error(path, topic, "required topic not in the bag")
    wanted = [
        conn
        for conn in reader.connections
        if contract.MOCAP_TOPIC_PATTERN.match(conn.topic)
        or conn.topic == contract.INFO_TOPIC
        or (skeleton and conn.topic == contract.SKELETON_TOPIC)
    ]
    start_ns = int(reader.start_time)
    end_ns = int(reader.end_time)
    raw: list[tuple[str, str, int, bytes]] = []
    try:
        # no wanted topic (a bag of other topics, nothing required): nothing to read, whereas
        # an empty selection would make the readers return every message
        for conn, log, data in reader.messages(connections=wanted) if wanted else ():
            raw.append((conn.topic, conn.msgtype, int(log), data))
    except Exception as err:  # corrupt chunks and CDR surface as assorted errors
        # a message before the broken chunk that does not decode fails first, as it would
        # have while reading; a corrupt chunk fails before any of its messages is known: name
        # what was being read
        _deserialize_in_order(path, raw, deserialize)
        where = "one of " + ", ".join(sorted({conn.topic for conn in wanted}))
        raise _error(path, where, f"corrupt data ({type(err).__name__}: {err})") from err

    mocap = {c.topic for c in wanted if contract.MOCAP_TOPIC_PATTERN.match(c.topic)}
    poses: dict[str, _Poses] | None = {} if jazzy else None
    if poses is not None:
        grouped: dict[str, tuple[list[int], list[bytes]]] = {}
        for topic, _, log, data in raw:
            if topic in mocap:
                logs, blobs = grouped.setdefault(topic, ([], []))
                logs.append(log)
                blobs.append(data)
        for topic, (logs, blobs) in grouped.items():
            decoded = _poses_of_cdr(logs, blobs)
            if decoded is None:  # an unusual layout: every message through the deserialiser
                poses = None
                break
            poses[topic] = decoded
    rest = raw if poses is None else [m for m in raw if m[0] not in mocap]
    samples: dict[str, list[tuple[int, Any]]] = {conn.topic: [] for conn in wanted}
    for topic, log, msg in _deserialize_in_order(path, rest, deserialize):
        samples[topic].append((log, msg))
    if poses is None:
        poses = {topic: _poses_of_messages(samples[topic]) for topic in mocap if samples[topic]}

    info_text = None
    info = None
    if samples.get(contract.INFO_TOPIC):
        info_text = samples[contract.INFO_TOPIC][0][1].data
        info = _parse_info(path, info_text)
    markers: dict[tuple[str, str], MarkerTrack] = {}
    for topic in sorted(samples):
        match = contract.MOCAP_TOPIC_PATTERN.match(topic)
        if match is None or topic not in poses:
            continue
        markers[(match["subject"], match["segment"])] = _marker_track(
            path, topic, poses[topic], start_ns
        )
    _check_required_samples(path, markers, required)
    track = None
    if skeleton and samples.get(contract.SKELETON_TOPIC):
        track = _skeleton_track(path, samples[contract.SKELETON_TOPIC], start_ns)
    return _Decoded(topics, start_ns, end_ns, info_text, info, markers, track)


def _check_required_samples(
    path: Path,
    markers: Mapping[tuple[str, str], MarkerTrack],
    required: Collection[tuple[str, str]],
) -> None:
    for subject, segment in required:
        if (subject, segment) not in markers:
            raise _error(path, contract.mocap_topic(subject, segment), "no messages")


def _variant(skeleton: bool) -> str:
    return "markers+skeleton" if skeleton else "markers"


def _to_cache(decoded: _Decoded) -> tuple[dict[str, Any], np.ndarray]:
    """The cache payload (JSON) and data (float64) of a decoded bag."""
    blocks: list[np.ndarray] = []
    markers = []
    for (subject, segment), track in decoded.markers.items():
        markers.append([subject, segment, track.topic, len(track), track.frame_id])
        blocks += [track.t, track.position.ravel(), track.orientation.ravel(), track.log_t]
    skeleton = None
    if decoded.skeleton is not None:
        track = decoded.skeleton
        skeleton = {
            "topic": track.topic,
            "frames": len(track),
            "frame_id": track.frame_id,
            "bodies": [[int(body) for body in frame] for frame in track.bodies],
        }
        blocks += [track.t, track.log_t]
        blocks += [positions.ravel() for frame in track.bodies for positions in frame.values()]
    payload = {
        "topics": [[topic, msgtype] for topic, msgtype in decoded.topics.items()],
        "start_ns": decoded.start_ns,
        "end_ns": decoded.end_ns,
        "info": decoded.info_text,
        "markers": markers,
        "skeleton": skeleton,
    }
    data = np.concatenate(blocks) if blocks else np.zeros(0)
    return payload, data.astype(np.float64, copy=False)


def _from_cache(path: Path, payload: dict[str, Any], data: np.ndarray) -> _Decoded | None:
    """A decoded bag from its cache entry; None if the entry does not add up (a miss)."""
    try:
        at = 0

        def take(count: int) -> np.ndarray:
            nonlocal at
            if count < 0 or at + count > data.size:
                raise ValueError("cache entry: data shorter than its description")
            block = data[at : at + count]
            at += count
            return block

        markers: dict[tuple[str, str], MarkerTrack] = {}
        for subject, segment, topic, n, frame_id in payload["markers"]:
            t = take(n)
            position = take(3 * n).reshape(n, 3)
            orientation = take(4 * n).reshape(n, 4)
            markers[(subject, segment)] = MarkerTrack(
                topic=topic,
                t=t,
                position=position,
                orientation=orientation,
                log_t=take(n),
                frame_id=frame_id,
            )
        track = None
        stored = payload["skeleton"]
        if stored is not None:
            frames = int(stored["frames"])
            t, log_t = take(frames), take(frames)
            bodies = tuple(
                {int(body): take(JOINT_COUNT * 3).reshape(JOINT_COUNT, 3) for body in frame}
                for frame in stored["bodies"]
            )
            if len(bodies) != frames:
                raise ValueError("cache entry: skeleton frames do not match")
            track = SkeletonTrack(
                topic=stored["topic"], t=t, log_t=log_t, bodies=bodies, frame_id=stored["frame_id"]
            )
        if at != data.size:
            raise ValueError("cache entry: data longer than its description")
        info_text = payload["info"]
        return _Decoded(
            topics={str(topic): str(msgtype) for topic, msgtype in payload["topics"]},
            start_ns=int(payload["start_ns"]),
            end_ns=int(payload["end_ns"]),
            info_text=info_text,
            info=None if info_text is None else _parse_info(path, info_text),
            markers=markers,
            skeleton=track,
        )
    except Exception:  # noqa: BLE001 - an entry that does not add up is a miss
        return None


def load_recording(
    path: str | Path,
    *,
    required: Collection[tuple[str, str]] = contract.REQUIRED_SEGMENTS,
    skeleton: bool = True,
    cache: bool = True,
) -> Recording:
    """Load a handover recording (docs/recordings.md) from a rosbag2 bag.

    The bag is read with ``rosbags.rosbag2.Reader`` and the ROS 2 Jazzy message definitions
    when its types are Jazzy's (else with ``rosbags``' ``AnyReader`` and the definitions
    stored in the bag). What was decoded is kept in an on-disk cache
    (:mod:`dmp_handover.recordings.cache`: ``~/.cache/dmp_handover`` by default,
    ``DMP_HANDOVER_CACHE=off`` disables it) and loaded from there while the bag is unchanged;
    a cached load returns the same arrays as a fresh one.

    Parameters
    ----------
    path : path-like
        A rosbag2 directory (MCAP or sqlite3), or a single ``.mcap`` / ``.db3`` file.
    required : collection of (subject, segment)
        Markers that must be present with at least one valid sample; default the two right
        hands.
    skeleton : bool
        Decode ``/body_tracking_data`` (the slowest part); False leaves ``Recording.skeleton``
        None.
    cache : bool
        Use the on-disk cache (when the environment enables it); False always decodes the bag
        and writes no entry.

    Returns
    -------
    Recording

    Raises
    ------
    RecordingError
        Missing path, not a bag, corrupt or empty bag, a required topic missing or without
        samples, a contract topic of the wrong message type, a mocap pose not in frame
        ``mocap``, an unreadable ``/experiment/info``. The message names the bag and the topic.
    """
    path = Path(path)
    if not path.exists():
        raise _error(path, None, "no such file or directory")
    key = _cache.bag_key(path, _variant(skeleton)) if cache else None
    entry = _cache.load_entry(key)
    decoded = None if entry is None else _from_cache(path, *entry)
    if decoded is None:
        decoded = _read_bag(path, required, skeleton)
        _cache.save_entry(key, *_to_cache(decoded))
    else:  # only a bag that loaded is cached: of the checks, those of `required` are left
        for subject, segment in required:
            topic = contract.mocap_topic(subject, segment)
            if topic not in decoded.topics:
                raise _error(path, topic, "required topic not in the bag")
        _check_required_samples(path, decoded.markers, required)
    name = decoded.info.get("sequence") if decoded.info else None
    return Recording(
        name=name
        if isinstance(name, str) and name
        else (path.stem if path.is_file() else path.name),
        path=path,
        info=decoded.info,
        markers=decoded.markers,
        skeleton=decoded.skeleton,
        start_time_ns=decoded.start_ns,
        duration=(decoded.end_ns - decoded.start_ns) / 1e9,
        topics=decoded.topics,
    )


def read_bag_index(directory: str | Path) -> dict[str, Any]:
    """The ``index.json`` of a directory of recordings (as written by ``make-bags``).

    Raises
    ------
    RecordingError
        No index, not JSON, or no ``demonstration`` among its ``sequences``.
    """
    index_path = Path(directory) / INDEX_FILE
    try:
        index = json.loads(index_path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise RecordingError(f"bag index {index_path}: not found") from None
    except (OSError, json.JSONDecodeError) as err:
        raise RecordingError(f"bag index {index_path}: unreadable ({err})") from err
    names = [s.get("name") for s in index.get("sequences", []) if isinstance(s, Mapping)]
    if not isinstance(index, dict) or index.get("demonstration") not in names:
        raise RecordingError(f"bag index {index_path}: no 'demonstration' among its 'sequences'")
    return index


#: The bundled real recordings (KTH human-human handovers), a folder of ``bags/`` with its own
#: ``index.json`` (``make-bags`` leaves it alone).
REAL_BAGS = "kth"


def bundled_real_recordings() -> tuple[Path, list[Path]]:
    """The bundled real recordings (``bags/kth``): ``(demonstration, [the others])``.

    Raises
    ------
    RecordingError
        As :func:`bundled_recordings`.
    """
    from dmp_handover.resources import bags_dir

    return bundled_recordings(bags_dir() / REAL_BAGS)


def default_demo_bag() -> Path:
    """The recording ``dmp-handover demo`` replays by default: the first real raw handover
    (120 Hz, grip forces) of another pair of people than the real demonstration's. The shipped
    ``dmp_kth.yaml`` is learned from that demonstration, so the demo is out of sample."""
    from dmp_handover.resources import bags_dir

    directory = bags_dir() / REAL_BAGS
    index = read_bag_index(directory)
    entries = {entry["name"]: entry for entry in index["sequences"]}
    demo_pair = entries[index["demonstration"]].get("pair")
    candidates = [entry for entry in index["sequences"] if entry.get("role") != "demonstration"]
    for wanted in (
        lambda e: e.get("pair") != demo_pair and e.get("kind") == "raw",
        lambda e: e.get("pair") != demo_pair,
        lambda e: True,
    ):
        chosen = [entry for entry in candidates if wanted(entry)]
        if chosen:
            return directory / chosen[0]["path"]
    raise RecordingError(f"{directory}: no real recording besides the demonstration")


def bundled_recordings(directory: str | Path | None = None) -> tuple[Path, list[Path]]:
    """The bundled recordings: ``(demonstration, [the other sequences])`` in index order.

    Parameters
    ----------
    directory : path-like, optional
        A directory written by ``make-bags``; default the package's ``bags/``.

    Raises
    ------
    RecordingError
        The index is missing or broken, or names a bag that is not there.
    """
    if directory is None:
        from dmp_handover.resources import bags_dir

        directory = bags_dir()
    directory = Path(directory)
    index = read_bag_index(directory)
    demo: Path | None = None
    others: list[Path] = []
    for sequence in index["sequences"]:
        bag = directory / sequence.get("path", sequence["name"])
        if not bag.exists():
            raise RecordingError(f"bag index {directory / INDEX_FILE}: {bag} does not exist")
        if sequence["name"] == index["demonstration"]:
            demo = bag
        else:
            others.append(bag)
    assert demo is not None  # read_bag_index checked it
    return demo, others
