"""The on-disk cache of decoded recordings (dmp_handover.recordings.cache) and the fast reader.

A cached load must give exactly what an uncached load gives; a changed bag, a corrupt entry or a
cache that cannot be written must never give stale data or an error.
"""

from __future__ import annotations

import os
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
    load_recording,
    reader,
)
from dmp_handover.recordings import cache as bag_cache
from dmp_handover.recordings.bag import jazzy_typestore

STORE = jazzy_typestore()
T0 = 1_700_000_000 * 10**9


@pytest.fixture
def cache_dir(tmp_path, monkeypatch) -> Path:
    """A cache directory of this test's own."""
    directory = tmp_path / "cache"
    monkeypatch.setenv(bag_cache.CACHE_ENV, str(directory))
    return directory


@pytest.fixture
def decodes(monkeypatch) -> list[Path]:
    """The bags actually decoded (cache misses), in order."""
    seen: list[Path] = []
    original = reader._read_bag

    def counting(path, required, skeleton):
        seen.append(Path(path))
        return original(path, required, skeleton)

    monkeypatch.setattr(reader, "_read_bag", counting)
    return seen




def _small_bag(path: Path, x: float = 0.0, subjects=contract.SUBJECTS, **kwargs) -> Path:
    with RecordingWriter(path, **kwargs) as writer:
        for subject in subjects:
            for k in range(5):
                stamp = T0 + k * 10_000_000
                topic = contract.mocap_topic(subject, "hand")
                writer.write(topic, stamp + 1000, mocap_pose(stamp, x))
    return path


def assert_same_recording(a, b) -> None:
    """Every field, array (values, dtype, shape) and mapping order equal."""
    assert (a.name, a.path, a.info, a.start_time_ns, a.duration) == (
        b.name, b.path, b.info, b.start_time_ns, b.duration,
    )  # fmt: skip
    assert list(a.topics.items()) == list(b.topics.items())
    assert list(a.markers) == list(b.markers)
    for key, track in a.markers.items():
        other = b.markers[key]
        assert (track.topic, track.frame_id) == (other.topic, other.frame_id)
        for name in ("t", "position", "orientation", "log_t"):
            x, y = getattr(track, name), getattr(other, name)
            assert x.dtype == y.dtype and x.shape == y.shape, (key, name)
            np.testing.assert_array_equal(x, y, err_msg=f"{key} {name}")
    assert (a.skeleton is None) == (b.skeleton is None)
    if a.skeleton is not None:
        s, o = a.skeleton, b.skeleton
        assert (s.topic, s.frame_id) == (o.topic, o.frame_id)
        np.testing.assert_array_equal(s.t, o.t)
        np.testing.assert_array_equal(s.log_t, o.log_t)
        assert len(s.bodies) == len(o.bodies)
        for frame, other_frame in zip(s.bodies, o.bodies, strict=True):
            assert list(frame) == list(other_frame)
            for body, positions in frame.items():
                assert positions.shape == other_frame[body].shape
                np.testing.assert_array_equal(positions, other_frame[body])


# ------------------------------------------------------------------ cached == uncached
@pytest.mark.parametrize("skeleton", [False, True])
def test_cached_load_equals_uncached_for_a_bundled_bag(cache_dir, decodes, skeleton):
    demo, _ = bundled_recordings()
    uncached = load_recording(demo, skeleton=skeleton, cache=False)
    assert not cache_dir.exists()  # cache=False writes nothing
    first = load_recording(demo, skeleton=skeleton)  # miss: decoded and written
    assert len(list(cache_dir.glob("*.npz"))) == 1
    second = load_recording(demo, skeleton=skeleton)  # hit
    assert decodes == [demo, demo]  # the uncached load and the miss; the hit read no bag
    assert_same_recording(first, uncached)
    assert_same_recording(second, uncached)
    assert second.skeleton is None if not skeleton else second.skeleton is not None
    # the arrays of a hit are writable like those of a fresh load
    assert second.marker("receiver", "hand").position.flags.writeable


def test_cached_load_of_every_bundled_bag_without_skeleton(cache_dir):
    demo, others = bundled_recordings()
    for bag in [demo, *others]:
        load_recording(bag, skeleton=False)
        assert_same_recording(
            load_recording(bag, skeleton=False), load_recording(bag, skeleton=False, cache=False)
        )


def test_sqlite3_and_single_file_bags_are_cached_too(cache_dir, decodes, tmp_path):
    demo, _ = bundled_recordings()
    sqlite = copy_recording(demo, tmp_path / "copy", storage="sqlite3")
    (mcap,) = demo.glob("*.mcap")
    single = shutil.copy2(mcap, tmp_path / "single.mcap")
    for bag in (sqlite, Path(single)):
        uncached = load_recording(bag, cache=False)
        load_recording(bag)
        assert_same_recording(load_recording(bag), uncached)
    assert len(decodes) == 4  # each: the uncached load and one miss


# ------------------------------------------------------------------ invalidation
def test_a_rewritten_bag_is_a_miss(cache_dir, decodes, tmp_path):
    path = _small_bag(tmp_path / "bag", x=0.1)
    assert load_recording(path).marker("giver", "hand").position[0, 0] == 0.1
    shutil.rmtree(path)
    _small_bag(path, x=0.2)  # the same path and sizes, other content
    assert load_recording(path).marker("giver", "hand").position[0, 0] == 0.2
    assert len(decodes) == 2
    assert len(list(cache_dir.glob("*.npz"))) == 1  # the entry of that bag was overwritten


def test_a_touched_storage_file_or_metadata_is_a_miss(cache_dir, decodes, tmp_path):
    path = _small_bag(tmp_path / "bag")
    load_recording(path)
    load_recording(path)
    assert len(decodes) == 1
    (storage,) = path.glob("*.mcap")
    stat = storage.stat()
    os.utime(storage, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000))
    load_recording(path)
    assert len(decodes) == 2
    metadata = path / "metadata.yaml"
    metadata.write_text(metadata.read_text() + "\n")
    load_recording(path)
    assert len(decodes) == 3


def test_a_changed_loader_is_a_miss(cache_dir, decodes, tmp_path, monkeypatch):
    path = _small_bag(tmp_path / "bag")
    load_recording(path)
    monkeypatch.setattr(bag_cache, "_loader_digest", lambda: "another loader")
    load_recording(path)
    assert len(decodes) == 2


def test_skeleton_and_markers_only_are_separate_entries(cache_dir, decodes):
    demo, _ = bundled_recordings()
    assert load_recording(demo, skeleton=False).skeleton is None
    assert load_recording(demo, skeleton=True).skeleton is not None
    assert load_recording(demo, skeleton=False).skeleton is None
    assert len(decodes) == 2


# ------------------------------------------------------------------ robustness
@pytest.mark.parametrize(
    "damage",
    [
        lambda p: p.write_bytes(b"not a zip file"),
        lambda p: p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2]),
        lambda p: p.write_bytes(b""),
    ],
    ids=["garbage", "truncated", "empty"],
)
def test_a_corrupt_entry_is_ignored_and_rewritten(cache_dir, decodes, damage):
    demo, _ = bundled_recordings()
    uncached = load_recording(demo, skeleton=False, cache=False)
    load_recording(demo, skeleton=False)
    (entry,) = cache_dir.glob("*.npz")
    damage(entry)
    assert_same_recording(load_recording(demo, skeleton=False), uncached)  # no error
    assert len(decodes) == 3  # the corrupt entry was a miss
    assert_same_recording(load_recording(demo, skeleton=False), uncached)
    assert len(decodes) == 3  # and was rewritten: a hit again


def test_an_entry_whose_data_does_not_add_up_is_a_miss(cache_dir, decodes, tmp_path):
    path = _small_bag(tmp_path / "bag")
    load_recording(path)
    (entry,) = cache_dir.glob("*.npz")
    with np.load(entry) as stored:
        header, data = stored["header"], stored["data"]
    np.savez(entry, header=header, data=data[:-3])  # the right key, too little data
    assert len(load_recording(path).marker("giver", "hand")) == 5
    assert len(decodes) == 2


def test_an_unwritable_cache_is_skipped(tmp_path, monkeypatch, decodes):
    blocker = tmp_path / "a_file"
    blocker.write_text("a file where the cache directory should be")
    monkeypatch.setenv(bag_cache.CACHE_ENV, str(blocker / "cache"))
    path = _small_bag(tmp_path / "bag")
    assert len(load_recording(path).marker("giver", "hand")) == 5
    assert len(load_recording(path).marker("giver", "hand")) == 5
    assert len(decodes) == 2


@pytest.mark.parametrize("value", ["off", "OFF", "0", "false", "none"])
def test_the_cache_can_be_disabled(tmp_path, monkeypatch, decodes, value):
    monkeypatch.setenv(bag_cache.CACHE_ENV, value)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert bag_cache.cache_dir() is None
    path = _small_bag(tmp_path / "bag")
    load_recording(path)
    load_recording(path)
    assert len(decodes) == 2
    assert not (tmp_path / "home").exists() and not (tmp_path / "xdg").exists()


def test_default_locations(tmp_path, monkeypatch):
    monkeypatch.delenv(bag_cache.CACHE_ENV, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert bag_cache.cache_dir() == tmp_path / "xdg" / "dmp_handover"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/ignored")
    assert bag_cache.cache_dir() == tmp_path / "home" / ".cache" / "dmp_handover"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert bag_cache.cache_dir() == tmp_path / "home" / ".cache" / "dmp_handover"
    monkeypatch.setenv(bag_cache.CACHE_ENV, str(tmp_path / "mine"))
    assert bag_cache.cache_dir() == tmp_path / "mine"


def test_old_entries_are_pruned(cache_dir, tmp_path, monkeypatch):
    monkeypatch.setattr(bag_cache, "MAX_ENTRIES", 2)
    paths = [_small_bag(tmp_path / f"bag{i}") for i in range(4)]
    for path in paths:
        load_recording(path)
        for entry in cache_dir.glob("*.npz"):  # distinct, increasing write times
            os.utime(entry, ns=(0, entry.stat().st_mtime_ns - 10**9))
    assert len(list(cache_dir.glob("*.npz"))) == 2
    kept = {
        bag_cache._entry_path(cache_dir, bag_cache.bag_key(p, "markers+skeleton")).name
        for p in paths[2:]
    }
    assert {p.name for p in cache_dir.glob("*.npz")} == kept


# ------------------------------------------------------------------ errors through the cache
def test_required_topics_are_checked_on_a_hit(cache_dir, decodes, tmp_path):
    path = _small_bag(tmp_path / "only_giver", subjects=("giver",))
    rec = load_recording(path, required=[("giver", "hand")])  # cached
    assert list(rec.markers) == [("giver", "hand")]
    with pytest.raises(RecordingError, match=r"only_giver, topic /mocap/receiver/hand: required"):
        load_recording(path)
    with pytest.raises(RecordingError, match=r"only_giver, topic /mocap/receiver/hand: required"):
        load_recording(path, cache=False)


def test_required_samples_are_checked_on_a_hit(cache_dir, tmp_path):
    path = tmp_path / "silent_receiver"
    with RecordingWriter(path) as writer:
        writer.add_connection("/mocap/receiver/hand", contract.POSE_STAMPED)
        writer.write("/mocap/giver/hand", T0, mocap_pose(T0, 0.0))
    load_recording(path, required=[("giver", "hand")])  # cached
    with pytest.raises(RecordingError, match=r"silent_receiver.*/mocap/receiver/hand.*no messages"):
        load_recording(path)


def test_a_bag_that_fails_is_not_cached(cache_dir, tmp_path):
    path = tmp_path / "wrong_frame"
    with RecordingWriter(path) as writer:
        writer.write("/mocap/giver/hand", T0, mocap_pose(T0, 0.0, frame="world"))
        writer.write("/mocap/receiver/hand", T0, mocap_pose(T0, 0.0))
    for _ in range(2):
        with pytest.raises(RecordingError, match=r"/mocap/giver/hand.*'world'"):
            load_recording(path)
    assert not list(cache_dir.glob("*.npz"))


# ------------------------------------------------------------------ the fast reader
@pytest.mark.parametrize("skeleton", [False, True])
def test_fast_reader_equals_anyreader(monkeypatch, skeleton):
    """rosbags.rosbag2.Reader + Jazzy types + vectorised poses == AnyReader + deserialiser."""
    demo, others = bundled_recordings()
    for bag in [demo, others[0]]:
        fast = load_recording(bag, skeleton=skeleton, cache=False)
        with monkeypatch.context() as patch:
            patch.setattr(reader, "_jazzy_decodes", lambda connections: False)
            slow = load_recording(bag, skeleton=skeleton, cache=False)
        assert_same_recording(fast, slow)


def test_jazzy_types_are_recognised():
    from rosbags.rosbag2 import Reader

    demo, _ = bundled_recordings()
    with Reader(demo) as bag:
        assert reader._jazzy_decodes(bag.connections)  # the bundled bags take the fast path
        other = [c._replace(digest="RIHS01_" + "0" * 64) for c in bag.connections]
        assert not reader._jazzy_decodes(other)  # another definition of a type: AnyReader
        unknown = [bag.connections[0]._replace(msgtype="my_pkg/msg/Thing", digest="")]
        assert not reader._jazzy_decodes(unknown)


def _raw_poses(frames: list[str]) -> tuple[list[int], list[bytes], list]:
    messages = [mocap_pose(T0 + 7 * k, 0.1 * k - 0.3, frame) for k, frame in enumerate(frames)]
    messages[1].pose.position.y = float("nan")
    messages[2].header.stamp.sec = -3  # int32 stamps keep their sign
    blobs = [bytes(STORE.serialize_cdr(m, contract.POSE_STAMPED)) for m in messages]
    return [T0 + k for k in range(len(frames))], blobs, messages


@pytest.mark.parametrize("frame", ["mocap", "", "w", "a_much_longer_frame_id", "mocäp"])
def test_vectorised_pose_decoding_equals_the_deserialiser(frame):
    logs, blobs, _ = _raw_poses([frame] * 6)
    fast = reader._poses_of_cdr(logs, blobs)
    assert fast is not None
    messages = [STORE.deserialize_cdr(b, contract.POSE_STAMPED) for b in blobs]
    slow = reader._poses_of_messages(list(zip(logs, messages, strict=True)))
    assert fast.frames == slow.frames == {frame}
    for name in ("log_ns", "stamp_ns", "position", "orientation"):
        x, y = getattr(fast, name), getattr(slow, name)
        assert x.dtype == y.dtype and x.shape == y.shape
        np.testing.assert_array_equal(x, y)


def test_vectorised_pose_decoding_declines_what_it_does_not_know():
    logs, blobs, _ = _raw_poses(["mocap"] * 3)
    assert reader._poses_of_cdr(logs, blobs) is not None
    same_size = reader._poses_of_cdr(*_raw_poses(["mocap", "world", "mocap"])[:2])
    assert same_size is not None and same_size.frames == {"mocap", "world"}
    mixed = _raw_poses(["mocap", "world_frame", "mocap"])
    assert reader._poses_of_cdr(*mixed[:2]) is None  # another size: one by one
    big_endian = [b"\x00\x00" + b[2:] for b in blobs]
    assert reader._poses_of_cdr(logs, big_endian) is None
    no_terminator = [b[:21] + b"x" + b[22:] for b in blobs]  # 'mocap' + NUL ends at byte 22
    assert reader._poses_of_cdr(logs, no_terminator) is None
    longer = [b + bytes(8) for b in blobs]  # the deserialiser's size check
    assert reader._poses_of_cdr(logs, longer) is None
    assert reader._poses_of_cdr(logs, [b[:-8] for b in blobs]) is None
    assert reader._poses_of_cdr([], []) is None
