"""The markers of a ``visualization_msgs/MarkerArray`` walked in its CDR bytes.

``skeleton_adapter`` needs five fields of each marker (id, action, header stamp and frame,
pose) out of nineteen; rclpy's deserialisation builds every nested object of every marker
through its class (about 2 ms for one body's 32 markers, 10x what the node then does with
them), and ``bag_replay``'s ``restamp`` only the stamps (rosbags' decoding and encoding: 5 ms
for a KTH skeleton). :func:`walk_markers` reads those fields with ``struct`` and steps over the
rest, in the layout rmw_fastrtps writes (plain CDR, XCDR1: each primitive aligned to its size
from the start of the payload, a string or sequence length to 4, the elements of an empty
sequence not aligned), for the ROS 2 Jazzy definition of ``Marker``. A test compares it with
rclpy's deserialisation on markers with every field filled; :func:`restamp_markers` rewrites
the stamps in place.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterator


def _structs(order: str) -> tuple[struct.Struct, ...]:
    return (struct.Struct(order + "I"), struct.Struct(order + "iI"),
            struct.Struct(order + "iii"), struct.Struct(order + "7d"))  # fmt: skip


_LITTLE, _BIG = _structs("<"), _structs(">")


def restamp_markers(data: bytes, mapping: Callable[[int], int]) -> bytes:
    """``data`` (a serialised ``MarkerArray``) with every non-zero header stamp (each marker's,
    and its texture's if set) replaced by ``mapping(stamp_ns)``, in place of the bytes: the
    rest of the message is unchanged to the bit.

    Raises
    ------
    ValueError
        As :func:`read_joint_markers`; or a mapped stamp outside int32 seconds.
    """
    out = bytearray(data)
    stamp = (_LITTLE if len(out) > 1 and out[1] == 1 else _BIG)[1]
    try:
        for offset, stamp_ns, *_rest, texture in walk_markers(data):
            for at, ns in ((offset, stamp_ns), texture):
                if ns:
                    stamp.pack_into(out, 4 + at, *divmod(int(mapping(ns)), 1_000_000_000))
    except struct.error as exc:
        raise ValueError(f"body_tracking_data: a stamp that does not fit ({exc})") from None
    return bytes(out)


def walk_markers(data: bytes) -> Iterator[tuple]:
    """Per marker of a serialised ``MarkerArray``: (offset of its header stamp in the payload,
    stamp ns, frame_id, id, action, position, orientation, (offset, ns) of its texture's header
    stamp).

    Raises
    ------
    ValueError
        If ``data`` is not a MarkerArray in CDR (truncated, an unknown encapsulation, a string
        that is not UTF-8), when the walk reaches the fault.
    """
    view = memoryview(data)
    if len(view) < 8 or view[0] != 0 or view[1] not in (0, 1):
        raise ValueError("body_tracking_data: not a CDR-encoded MarkerArray")
    u32, stamp, ints, pose = _LITTLE if view[1] == 1 else _BIG
    payload = view[4:]
    end = len(payload)
    get_u32, get_stamp, get_ints, get_pose = (u32.unpack_from, stamp.unpack_from,
                                              ints.unpack_from, pose.unpack_from)  # fmt: skip

    def skip_string(o: int) -> int:
        o = (o + 3) & -4
        return o + 4 + get_u32(payload, o)[0]

    def skip_bytes(o: int, size: int, align: int) -> int:  # a sequence of fixed-size elements
        o = (o + 3) & -4
        n = get_u32(payload, o)[0]
        o += 4
        if n:
            o = ((o + align - 1) & -align) + n * size
        return o

    try:
        o = 0
        (count,) = get_u32(payload, o)
        o = 4
        for _ in range(count):
            at = (o + 3) & -4
            sec, nanosec = get_stamp(payload, at)  # header.stamp
            o = at + 8
            (length,) = get_u32(payload, o)  # header.frame_id
            frame_id = str(payload[o + 4 : o + 3 + length], "utf-8") if length else ""
            o = skip_string(o + 4 + length)  # ns
            o = (o + 3) & -4
            marker_id, _kind, action = get_ints(payload, o)
            o = ((o + 12 + 7) & -8)
            x, y, z, qx, qy, qz, qw = get_pose(payload, o)
            o += 56 + 24  # pose, scale (3 doubles)
            o += 16 + 8 + 1  # color (4 floats), lifetime (int32, uint32), frame_locked
            o = skip_bytes(o, 24, 8)  # points
            o = skip_bytes(o, 16, 4)  # colors
            o = skip_string(o)  # texture_resource
            texture_at = (o + 3) & -4
            t_sec, t_nanosec = get_stamp(payload, texture_at)  # texture.header.stamp
            o = texture_at + 8
            o = skip_string(o)  # texture.header.frame_id
            o = skip_string(o)  # texture.format
            o = skip_bytes(o, 1, 1)  # texture.data
            o = skip_bytes(o, 8, 4)  # uv_coordinates
            o = skip_string(o)  # text
            o = skip_string(o)  # mesh_resource
            o = skip_string(o)  # mesh_file.filename
            o = skip_bytes(o, 1, 1)  # mesh_file.data
            o += 1  # mesh_use_embedded_materials
            if o > end:
                raise ValueError("body_tracking_data: truncated MarkerArray")
            yield (at, sec * 1_000_000_000 + nanosec, frame_id, marker_id, action, (x, y, z),
                   (qx, qy, qz, qw), (texture_at, t_sec * 1_000_000_000 + t_nanosec))
    except struct.error as exc:
        raise ValueError(f"body_tracking_data: truncated MarkerArray ({exc})") from None
    except UnicodeDecodeError as exc:
        raise ValueError(f"body_tracking_data: a frame_id that is not UTF-8 ({exc})") from None
