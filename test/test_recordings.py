"""Recording I/O (docs/recordings.md): round trip, an independent reader, sqlite3, errors."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from recording_helpers import mocap_pose

from dmp_handover.errors import RecordingError
from dmp_handover.recordings import (
    RecordingWriter,
    bundled_recordings,
    contract,
    copy_recording,
    iter_raw_messages,
    load_recording,
    read_bag_index,
    read_topics,
    recording_differences,
)
from dmp_handover.recordings.azure_kinect import HAND_RIGHT, JOINT_COUNT, split_marker_id
from dmp_handover.recordings.bag import jazzy_typestore
from dmp_handover.recordings.cache import CACHE_ENV
from dmp_handover.recordings.synthesis import synthesize_sequence, write_sequence

STORE = jazzy_typestore()
T0 = 1_700_000_000 * 10**9


@pytest.fixture(scope="module", autouse=True)
def _private_cache(tmp_path_factory):
    """This module's throwaway bags go to a cache of its own, not the user's."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv(CACHE_ENV, str(tmp_path_factory.mktemp("cache")))
        yield


@pytest.fixture(scope="module")
def sequence():
    """One synthesised handover (seed 7, a double-step sequence so every feature occurs)."""
    return synthesize_sequence(7, 3)


@pytest.fixture(scope="module")
def bag(sequence, tmp_path_factory) -> Path:
    return write_sequence(sequence, tmp_path_factory.mktemp("bags") / "seq")


@pytest.fixture(scope="module")
def recording(bag):
    return load_recording(bag)




def _small_bag(path: Path, topics=("giver", "receiver"), n: int = 5, **kwargs) -> Path:
    with RecordingWriter(path, **kwargs) as writer:
        for subject in topics:
            for k in range(n):
                stamp = T0 + k * 10_000_000
                writer.write(
                    contract.mocap_topic(subject, "hand"), stamp + 1000, mocap_pose(stamp, 0.1 * k)
                )
    return path


# ------------------------------------------------------------------ round trip
def test_round_trip_keeps_every_sample_with_its_capture_time(sequence, recording):
    assert set(recording.markers) == {(s, g) for s in contract.SUBJECTS for g in contract.SEGMENTS}
    for samples in sequence.markers:
        match = contract.MOCAP_TOPIC_PATTERN.match(samples.topic)
        track = recording.marker(match["subject"], match["segment"])
        assert len(track) == samples.t.shape[0]  # dropped samples stay dropped, nothing added
        # the first message (the info) is at the sequence's time 0, stamps are rounded to 1 ns
        np.testing.assert_allclose(track.t, samples.t, atol=1e-9)
        np.testing.assert_allclose(track.log_t - track.t, samples.log_delay, atol=2e-9)
        np.testing.assert_array_equal(track.position, samples.position)  # float64 survives CDR
        np.testing.assert_array_equal(track.orientation, samples.orientation)
        assert np.all(np.diff(track.t) > 0)
        assert np.all(np.isfinite(track.position))


def test_round_trip_gaps_are_gaps(recording, sequence):
    period = 1.0 / sequence.setup.mocap.rate_hz
    gaps = [np.max(np.diff(track.t)) for track in recording.markers.values()]
    assert max(gaps) > 1.5 * period  # seed 7 drops samples somewhere: they show as longer steps


def test_round_trip_skeleton(sequence, recording):
    samples = sequence.skeleton
    skeleton = recording.skeleton
    assert skeleton is not None and len(skeleton) == samples.t.shape[0]
    seen = samples.body_id >= 0
    np.testing.assert_allclose(skeleton.t[seen], samples.t[seen], atol=1e-9)
    # a frame without a body has no stamp: its time is estimated from the median latency, which
    # is off by the latency jitter (clipped at half the mean latency, <= 33 ms)
    np.testing.assert_allclose(skeleton.t[~seen], samples.t[~seen], atol=0.033)
    assert np.all(np.diff(skeleton.t) >= 0)
    for f, frame in enumerate(skeleton.bodies):
        if not seen[f]:
            assert frame == {}
            continue
        assert list(frame) == [samples.body_id[f]]
        positions = frame[samples.body_id[f]]
        tracked = samples.tracked[f]
        np.testing.assert_array_equal(positions[tracked], samples.position[f][tracked])
        assert np.all(np.isnan(positions[~tracked]))
    t, hand = skeleton.joint("HAND_RIGHT")
    assert t.shape[0] == int(np.sum(samples.tracked[:, HAND_RIGHT]))
    assert hand.shape == (t.shape[0], 3)


def test_round_trip_info(sequence, recording):
    assert recording.info == json.loads(json.dumps(sequence.info, sort_keys=True))
    assert recording.name == sequence.name
    assert recording.exchange_time == pytest.approx(sequence.model.exchange_time, abs=1e-6)
    position, quaternion = recording.camera_in_mocap
    np.testing.assert_allclose(position, sequence.setup.camera.position)
    np.testing.assert_allclose(quaternion, sequence.setup.camera.quaternion, atol=1e-6)


def test_interpolate_between_samples(recording):
    track = recording.marker("giver", "hand")
    mid = 0.5 * (track.t[10] + track.t[11])
    np.testing.assert_allclose(
        track.interpolate(mid), 0.5 * (track.position[10] + track.position[11])
    )
    with pytest.raises(ValueError, match="times"):
        track.interpolate(track.t[-1] + 1.0)


# ------------------------------------------------------------------ independent reader
def test_mcap_package_reads_the_same_messages(bag, recording):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    (mcap_file,) = bag.glob("*.mcap")
    poses: dict[str, list] = {}
    frames = []
    info = None
    with mcap_file.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            if channel.topic.startswith("/mocap/"):
                stamp = decoded.header.stamp.sec * 10**9 + decoded.header.stamp.nanosec
                p = decoded.pose.position
                poses.setdefault(channel.topic, []).append(
                    (stamp, message.log_time, (p.x, p.y, p.z))
                )
            elif channel.topic == contract.SKELETON_TOPIC:
                frames.append(
                    {
                        m.id: (m.pose.position.x, m.pose.position.y, m.pose.position.z)
                        for m in decoded.markers
                    }
                )
            elif channel.topic == contract.INFO_TOPIC:
                info = json.loads(decoded.data)
    assert info == recording.info
    start = recording.start_time_ns
    for (subject, segment), track in recording.markers.items():
        rows = poses[contract.mocap_topic(subject, segment)]
        np.testing.assert_array_equal([r[2] for r in rows], track.position)
        np.testing.assert_allclose([(r[0] - start) / 1e9 for r in rows], track.t, atol=1e-9)
        np.testing.assert_allclose([(r[1] - start) / 1e9 for r in rows], track.log_t, atol=1e-9)
    assert len(frames) == len(recording.skeleton)
    for frame, bodies in zip(frames, recording.skeleton.bodies, strict=True):
        for marker, point in frame.items():
            body, joint = split_marker_id(marker)
            np.testing.assert_array_equal(bodies[body][joint], point)
        assert len(frame) == sum(int(np.sum(~np.isnan(p[:, 0]))) for p in bodies.values())


def test_writer_accepts_raw_cdr_with_a_type_name(tmp_path):
    """The robot recorder's path: bytes from a raw subscription plus the ROS type name."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    t = STORE.types
    msg = t["sensor_msgs/msg/JointState"](
        header=t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=5, nanosec=7), frame_id=""
        ),
        name=["lwr_a1_joint", "lwr_a2_joint"],
        position=np.array([0.1, -0.2]),
        velocity=np.array([]),
        effort=np.array([]),
    )
    raw = bytes(STORE.serialize_cdr(msg, "sensor_msgs/msg/JointState"))
    path = tmp_path / "robot"
    with RecordingWriter(path) as writer:
        writer.add_connection("/joint_states", "sensor_msgs/msg/JointState")
        writer.write("/joint_states", 5_000_000_007, raw)
    (message,) = list(iter_raw_messages(path))
    assert (message.topic, message.msgtype, message.timestamp_ns, message.data) == (
        "/joint_states", "sensor_msgs/msg/JointState", 5_000_000_007, raw,
    )  # fmt: skip
    with next(path.glob("*.mcap")).open("rb") as stream:
        ((_, _, _, decoded),) = make_reader(
            stream, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages()
    assert list(decoded.name) == ["lwr_a1_joint", "lwr_a2_joint"]
    assert list(decoded.position) == [0.1, -0.2] and list(decoded.velocity) == []


def test_recordings_compare_by_content_not_compressed_bytes(tmp_path):
    """Same messages with and without chunk compression: other file bytes, no difference;
    one message changed, or one more message: a difference that names it."""
    plain = _small_bag(tmp_path / "plain" / "bag", compression=None)
    packed = _small_bag(tmp_path / "packed" / "bag", compression="zstd")
    assert next(plain.glob("*.mcap")).read_bytes() != next(packed.glob("*.mcap")).read_bytes()
    assert recording_differences(plain, packed) == []
    moved = tmp_path / "moved" / "bag"
    with RecordingWriter(moved) as writer:
        for subject in ("giver", "receiver"):
            for k in range(5):
                stamp = T0 + k * 10_000_000
                x = 0.1 * k + (1e-9 if (subject, k) == ("receiver", 3) else 0.0)
                writer.write(contract.mocap_topic(subject, "hand"), stamp + 1000,
                             mocap_pose(stamp, x))
    (difference,) = recording_differences(plain, moved)  # log-time order: g0 r0 g1 r1 ... r3
    assert difference.startswith("message 7: /mocap/receiver/hand at 1700000000030001000 ns")
    longer = _small_bag(tmp_path / "longer" / "bag", n=6)
    assert any("message_count" in d for d in recording_differences(plain, longer))


def test_writer_refuses_bad_use(tmp_path):
    path = tmp_path / "w"
    with RecordingWriter(path) as writer:
        with pytest.raises(ValueError, match="not declared"):
            writer.write("/x", 1, b"\x00\x01\x00\x00")
        writer.add_connection("/x", "std_msgs/msg/String")
        with pytest.raises(ValueError, match="declared already"):
            writer.add_connection("/x", "std_msgs/msg/String")
        with pytest.raises(ValueError, match="carries std_msgs/msg/String"):
            writer.write("/x", 1, mocap_pose(1, 0.0))
        with pytest.raises(ValueError, match="timestamp_ns"):
            writer.write("/x", -1, b"\x00\x01\x00\x00")
        with pytest.raises(TypeError, match="raw=True"):
            writer.write("/x", 1, object())
        with pytest.raises(ValueError, match="not a ROS 2 Jazzy type"):
            writer.add_connection("/y", "my_pkg/msg/Thing")
        with pytest.raises(ValueError, match="topic"):
            writer.add_connection("relative", "std_msgs/msg/String")
    with pytest.raises(RecordingError, match=str(path)):
        RecordingWriter(path)
    with pytest.raises(ValueError, match="storage"):
        RecordingWriter(tmp_path / "v", storage="rosbag1")


# ------------------------------------------------------------------ sqlite3
def test_sqlite3_copy_reads_identically(bag, recording, tmp_path):
    copy = copy_recording(bag, tmp_path / "copy", storage="sqlite3")
    assert list(copy.glob("*.db3"))
    again = load_recording(copy)
    assert again.info == recording.info and again.topics == recording.topics
    assert again.start_time_ns == recording.start_time_ns
    for key, track in recording.markers.items():
        np.testing.assert_array_equal(again.markers[key].t, track.t)
        np.testing.assert_array_equal(again.markers[key].position, track.position)
    for a, b in zip(again.skeleton.bodies, recording.skeleton.bodies, strict=True):
        assert a.keys() == b.keys()
        for body in a:
            np.testing.assert_array_equal(a[body], b[body])
    raw_a = [(m.topic, m.msgtype, m.timestamp_ns, m.data) for m in iter_raw_messages(copy)]
    raw_b = [(m.topic, m.msgtype, m.timestamp_ns, m.data) for m in iter_raw_messages(bag)]
    assert raw_a == raw_b


# ------------------------------------------------------------------ raw messages
def test_iter_raw_messages_in_log_time_order(bag, recording):
    messages = list(iter_raw_messages(bag))
    times = [m.timestamp_ns for m in messages]
    assert times == sorted(times)
    assert messages[0].topic == contract.INFO_TOPIC and times[0] == recording.start_time_ns
    assert {m.topic: m.msgtype for m in messages} == read_topics(bag)
    hands = list(iter_raw_messages(bag, topics=["/mocap/giver/hand"]))
    assert len(hands) == len(recording.marker("giver", "hand"))
    with pytest.raises(RecordingError, match="/mocap/nobody/hand"):
        iter_raw_messages(bag, topics=["/mocap/nobody/hand"])


def test_foreign_single_mcap_file_is_read(tmp_path):
    """A bag not written by rosbags (the mcap package's ROS 2 writer, no metadata.yaml)."""
    from mcap_ros2.writer import Writer as McapRos2Writer

    msgdef, _ = STORE.generate_msgdef(contract.POSE_STAMPED, ros_version=2)
    path = tmp_path / "foreign.mcap"
    with path.open("wb") as stream:
        writer = McapRos2Writer(stream)
        schema = writer.register_msgdef(contract.POSE_STAMPED, msgdef)
        for subject in contract.SUBJECTS:
            for k in range(4):
                stamp = T0 + k * 10_000_000
                header = {
                    "stamp": {"sec": stamp // 10**9, "nanosec": stamp % 10**9},
                    "frame_id": "mocap",
                }
                pose = {
                    "position": {"x": 0.1 * k, "y": 0.0, "z": 1.0},
                    "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                }
                message = {"header": header, "pose": pose}
                writer.write_message(
                    contract.mocap_topic(subject, "hand"), schema, message, log_time=stamp + 5000
                )
        writer.finish()
    rec = load_recording(path)
    track = rec.marker("receiver", "hand")
    np.testing.assert_allclose(track.position[:, 0], [0.0, 0.1, 0.2, 0.3])
    np.testing.assert_allclose(track.t, [-5e-6, 0.01 - 5e-6, 0.02 - 5e-6, 0.03 - 5e-6], atol=1e-9)
    assert rec.info is None and rec.exchange_time is None and rec.skeleton is None


def test_stamps_out_of_order_are_sorted(tmp_path):
    path = tmp_path / "shuffled"
    with RecordingWriter(path) as writer:
        for subject in contract.SUBJECTS:
            for k in (2, 0, 1, 1):  # a repeated stamp keeps its first sample
                stamp = T0 + k * 10_000_000
                writer.write(
                    contract.mocap_topic(subject, "hand"), T0 + 10**8, mocap_pose(stamp, float(k))
                )
    track = load_recording(path).marker("giver", "hand")
    np.testing.assert_array_equal(track.position[:, 0], [0.0, 1.0, 2.0])
    assert np.all(np.diff(track.t) > 0)


# ------------------------------------------------------------------ errors
def test_missing_path(tmp_path):
    with pytest.raises(RecordingError, match="nothing_here"):
        load_recording(tmp_path / "nothing_here")


def test_not_a_bag(tmp_path):
    (tmp_path / "empty_dir").mkdir()
    with pytest.raises(RecordingError, match="empty_dir"):
        load_recording(tmp_path / "empty_dir")


def test_missing_required_topic_names_bag_and_topic(tmp_path):
    path = _small_bag(tmp_path / "only_giver", topics=("giver",))
    with pytest.raises(RecordingError, match=r"only_giver.*/mocap/receiver/hand"):
        load_recording(path)
    rec = load_recording(path, required=[("giver", "hand")])
    with pytest.raises(RecordingError, match=r"only_giver.*/mocap/giver/elbow"):
        rec.marker("giver", "elbow")


def test_wrong_type_names_bag_and_topic(tmp_path):
    path = tmp_path / "wrong_type"
    with RecordingWriter(path) as writer:
        writer.write("/mocap/giver/hand", T0, STORE.types[contract.STRING](data="x"))
        writer.write("/mocap/receiver/hand", T0, mocap_pose(T0, 0.0))
    with pytest.raises(RecordingError, match=r"wrong_type.*/mocap/giver/hand.*PoseStamped"):
        load_recording(path)


def test_wrong_frame_names_topic(tmp_path):
    path = tmp_path / "wrong_frame"
    with RecordingWriter(path) as writer:
        writer.write("/mocap/giver/hand", T0, mocap_pose(T0, 0.0, frame="world"))
        writer.write("/mocap/receiver/hand", T0, mocap_pose(T0, 0.0))
    with pytest.raises(RecordingError, match=r"/mocap/giver/hand.*'world'"):
        load_recording(path)


def test_empty_bag(tmp_path):
    path = tmp_path / "empty"
    with RecordingWriter(path) as writer:
        writer.add_connection("/mocap/giver/hand", contract.POSE_STAMPED)
        writer.add_connection("/mocap/receiver/hand", contract.POSE_STAMPED)
    with pytest.raises(RecordingError, match=r"empty.*no messages"):
        load_recording(path)
    with pytest.raises(RecordingError, match=r"empty.*no messages"):
        iter_raw_messages(path)


def test_required_topic_without_messages(tmp_path):
    path = tmp_path / "silent_receiver"
    with RecordingWriter(path) as writer:
        writer.add_connection("/mocap/receiver/hand", contract.POSE_STAMPED)
        writer.write("/mocap/giver/hand", T0, mocap_pose(T0, 0.0))
    with pytest.raises(RecordingError, match=r"silent_receiver.*/mocap/receiver/hand.*no messages"):
        load_recording(path)


def test_truncated_bag(bag, tmp_path):
    broken = tmp_path / "truncated"
    shutil.copytree(bag, broken)
    (storage,) = broken.glob("*.mcap")
    data = storage.read_bytes()
    storage.write_bytes(data[: len(data) // 2])
    with pytest.raises(RecordingError, match="truncated"):
        load_recording(broken)


def test_corrupt_chunk_names_bag(bag, tmp_path):
    broken = tmp_path / "scrambled"
    shutil.copytree(bag, broken)
    (storage,) = broken.glob("*.mcap")
    data = bytearray(storage.read_bytes())
    middle = len(data) // 3
    data[middle : middle + 200] = bytes(200)  # inside the compressed chunks
    storage.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match="scrambled"):
        load_recording(broken)


def test_bad_info_names_the_info_topic(tmp_path):
    path = tmp_path / "bad_info"
    _small_bag(path)
    with RecordingWriter(tmp_path / "bad_info2") as writer:
        writer.write(contract.INFO_TOPIC, T0, STORE.types[contract.STRING](data="{not json"))
        for subject in contract.SUBJECTS:
            writer.write(contract.mocap_topic(subject, "hand"), T0 + 1, mocap_pose(T0, 0.0))
    with pytest.raises(RecordingError, match=r"bad_info2.*/experiment/info.*not JSON"):
        load_recording(tmp_path / "bad_info2")


# ------------------------------------------------------------------ bundled set
def test_bundled_recordings_mark_the_demonstration():
    demo, others = bundled_recordings()
    assert demo.name == "handover_00" and len(others) >= 7
    assert demo not in others and all(p.is_dir() for p in [demo, *others])
    index = read_bag_index(demo.parent)
    assert index["demonstration"] == "handover_00"
    rec = load_recording(demo, skeleton=False)
    assert rec.info["role"] == "demonstration"


def test_bundled_bags_are_small():
    demo, _ = bundled_recordings()
    total = sum(f.stat().st_size for f in demo.parent.rglob("*") if f.is_file())
    assert total < 20 * 1024 * 1024


def test_bundled_skeleton_follows_the_driver_layout():
    demo, _ = bundled_recordings()
    rec = load_recording(demo)
    skeleton = rec.skeleton
    assert skeleton is not None and skeleton.frame_id == contract.CAMERA_FRAME
    counts = [np.sum(~np.isnan(p[:, 0])) for frame in skeleton.bodies for p in frame.values()]
    assert max(counts) == JOINT_COUNT  # all 32 joints when fully tracked
    # 30 Hz frames; latency of tens of milliseconds shows as log time after capture time
    assert np.median(np.diff(skeleton.t)) == pytest.approx(1 / 30, abs=1e-3)
    assert 0.03 <= float(np.median(skeleton.log_t - skeleton.t)) <= 0.07


def test_restamper_maps_every_header_stamp_and_leaves_the_rest():
    """Restamper (bag_replay's restamp): each marker's header stamp mapped, an unset stamp (the
    marker texture's) left at zero, every other field unchanged; a type without a header passes
    undecoded; an unknown type is refused by name."""
    from dmp_handover.recordings.restamp import Restamper

    store = jazzy_typestore()
    t = store.types
    stamp = t["builtin_interfaces/msg/Time"]
    marker = t["visualization_msgs/msg/Marker"](
        header=t["std_msgs/msg/Header"](stamp=stamp(sec=1_700_000_000, nanosec=5), frame_id="cam"),
        ns="", id=7, type=2, action=0,
        pose=t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=0.1, y=0.2, z=0.3),
            orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)),
        scale=t["geometry_msgs/msg/Vector3"](x=0.05, y=0.05, z=0.05),
        color=t["std_msgs/msg/ColorRGBA"](r=1.0, g=0.0, b=0.0, a=1.0),
        lifetime=t["builtin_interfaces/msg/Duration"](sec=0, nanosec=0), frame_locked=False,
        points=[], colors=[], texture_resource="",
        texture=t["sensor_msgs/msg/CompressedImage"](
            header=t["std_msgs/msg/Header"](stamp=stamp(sec=0, nanosec=0), frame_id=""),
            format="", data=np.zeros(0, np.uint8)),
        uv_coordinates=[], text="", mesh_resource="",
        mesh_file=t["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, np.uint8)),
        mesh_use_embedded_materials=False,
    )  # fmt: skip
    kind = "visualization_msgs/msg/MarkerArray"
    data = bytes(store.serialize_cdr(t[kind](markers=[marker, marker]), kind))
    shift = 97_000_000_123_456_789
    restamp = Restamper(lambda ns: ns + shift)
    out = store.deserialize_cdr(restamp(data, kind), kind)
    for m in out.markers:
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == (1_797_000_000, 123_456_794)
        assert (m.texture.header.stamp.sec, m.texture.header.stamp.nanosec) == (0, 0)
        m.header.stamp.sec, m.header.stamp.nanosec = 1_700_000_000, 5
    assert bytes(store.serialize_cdr(out, kind)) == data  # nothing else changed
    text = bytes(store.serialize_cdr(t["std_msgs/msg/String"](data="{}"), "std_msgs/msg/String"))
    assert restamp(text, "std_msgs/msg/String") is text
    with pytest.raises(RecordingError, match="nope/msg/Thing"):
        restamp(text, "nope/msg/Thing")
