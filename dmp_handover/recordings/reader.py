"""Loading a handover recording that follows CONTRACTS.md section 2 into numpy arrays.

:func:`load_recording` reads any rosbag2 bag of the contract (written by this project or not,
MCAP or sqlite3) and returns a :class:`Recording`: one :class:`MarkerTrack` per motion-capture
marker, the Kinect-like skeleton as a :class:`SkeletonTrack`, and the ``/experiment/info``
dictionary.

Time base: every ``t`` array is in seconds since the log time of the bag's first message, taken
from the messages' ``header.stamp`` (the capture time), so a sensor's latency shows as
``log_t > t``. A marker that was not seen is a missing sample (gaps stay gaps, nothing is
interpolated or filled with NaN).
"""

from __future__ import annotations

import json
import math
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dmp_handover.errors import RecordingError
from dmp_handover.recordings import contract
from dmp_handover.recordings.azure_kinect import JOINT_COUNT, JOINT_INDEX, split_marker_id
from dmp_handover.recordings.bag import open_bag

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
    """A loaded handover recording (CONTRACTS.md section 2).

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


def _marker_track(
    path: Path, topic: str, samples: list[tuple[int, Any]], start_ns: int
) -> MarkerTrack:
    log_ns = np.array([log for log, _ in samples], dtype=np.int64)
    stamp_ns = np.array([_stamp_ns(msg.header) for _, msg in samples], dtype=np.int64)
    frames = {msg.header.frame_id for _, msg in samples}
    if frames != {contract.MOCAP_FRAME}:
        found = ", ".join(repr(f) for f in sorted(frames))
        raise _error(path, topic, f"expected header.frame_id 'mocap', found {found}")
    position = np.array(
        [(m.pose.position.x, m.pose.position.y, m.pose.position.z) for _, m in samples], dtype=float
    ).reshape(-1, 3)
    orientation = np.array(
        [
            (m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w)
            for _, m in samples
        ],
        dtype=float,
    ).reshape(-1, 4)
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


def load_recording(
    path: str | Path,
    *,
    required: Collection[tuple[str, str]] = contract.REQUIRED_SEGMENTS,
    skeleton: bool = True,
) -> Recording:
    """Load a handover recording (CONTRACTS.md section 2) from a rosbag2 bag.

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
    with open_bag(path) as reader:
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
        duration = (int(reader.end_time) - start_ns) / 1e9
        samples: dict[str, list[tuple[int, Any]]] = {conn.topic: [] for conn in wanted}
        current: str | None = None
        try:
            for conn, log, data in reader.messages(connections=wanted):
                current = conn.topic
                samples[conn.topic].append((int(log), reader.deserialize(data, conn.msgtype)))
                current = None
        except Exception as err:  # corrupt chunks and CDR surface as assorted errors
            # a corrupt chunk fails before any of its messages is known: name what was being read
            where = current or "one of " + ", ".join(sorted(samples))
            raise _error(path, where, f"corrupt data ({type(err).__name__}: {err})") from err

    info = None
    if samples.get(contract.INFO_TOPIC):
        info = _parse_info(path, samples[contract.INFO_TOPIC][0][1].data)
    markers: dict[tuple[str, str], MarkerTrack] = {}
    for topic, topic_samples in sorted(samples.items()):
        match = contract.MOCAP_TOPIC_PATTERN.match(topic)
        if match is None or not topic_samples:
            continue
        markers[(match["subject"], match["segment"])] = _marker_track(
            path, topic, topic_samples, start_ns
        )
    for subject, segment in required:
        if (subject, segment) not in markers:
            raise _error(path, contract.mocap_topic(subject, segment), "no messages")
    track = None
    if skeleton and samples.get(contract.SKELETON_TOPIC):
        track = _skeleton_track(path, samples[contract.SKELETON_TOPIC], start_ns)
    name = info.get("sequence") if info else None
    return Recording(
        name=name
        if isinstance(name, str) and name
        else (path.stem if path.is_file() else path.name),
        path=path,
        info=info,
        markers=markers,
        skeleton=track,
        start_time_ns=start_ns,
        duration=duration,
        topics=topics,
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
