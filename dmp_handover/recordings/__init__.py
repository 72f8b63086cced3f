"""Handover recordings: the bag format (docs/recordings.md), reading, writing, synthesis.

>>> from dmp_handover.recordings import load_recording, bundled_recordings
>>> demo_path, others = bundled_recordings()                       # doctest: +SKIP
>>> rec = load_recording(demo_path)                                 # doctest: +SKIP
>>> hand = rec.marker("receiver", "hand")                           # doctest: +SKIP
>>> hand.t, hand.position                                           # doctest: +SKIP

The synthesis (``dmp_handover.recordings.synthesis``) is imported on demand.
"""

from dmp_handover.recordings.bag import (
    RawMessage,
    RecordingWriter,
    copy_recording,
    iter_raw_messages,
    read_topics,
    recording_differences,
)
from dmp_handover.recordings.reader import (
    MarkerTrack,
    Recording,
    SkeletonTrack,
    bundled_real_recordings,
    bundled_recordings,
    default_demo_bag,
    load_recording,
    read_bag_index,
)

__all__ = [
    "MarkerTrack",
    "RawMessage",
    "Recording",
    "RecordingWriter",
    "SkeletonTrack",
    "bundled_real_recordings",
    "bundled_recordings",
    "copy_recording",
    "default_demo_bag",
    "iter_raw_messages",
    "load_recording",
    "read_bag_index",
    "read_topics",
    "recording_differences",
]
