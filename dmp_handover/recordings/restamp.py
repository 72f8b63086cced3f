"""Header stamps of recorded messages moved onto another clock.

A recording replayed to a graph on the system clock (no ``/clock``, ``use_sim_time`` false),
as a robot runs in a lab, has to carry the stamps a live sensor would give its data: the
system time at which it is played, not the time it was recorded. :class:`Restamper` rewrites
every ``std_msgs/Header`` stamp of a serialised message (at any depth: each marker of a
``MarkerArray`` has its own) by a mapping of the recording's time to the new clock; a stamp of
zero (unset, e.g. a marker texture's) stays zero. A ``MarkerArray`` (the skeleton) is
rewritten in place of its bytes (:func:`~dmp_handover.recordings.marker_cdr.restamp_markers`:
about 0.1 ms for 32 markers, against 3-5 ms to decode and encode it); any other type with a
header is decoded and encoded again with ``rosbags`` and the ROS 2 Jazzy definitions, whose
code for a type is generated when :meth:`Restamper.has_header` first sees it (tens of ms,
not at the first message); a type without a header is passed through as it is, undecoded.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rosbags.interfaces import Nodetype

from dmp_handover.errors import RecordingError
from dmp_handover.recordings.bag import jazzy_typestore
from dmp_handover.recordings.marker_cdr import restamp_markers

HEADER_TYPE = "std_msgs/msg/Header"
MARKER_ARRAY_TYPE = "visualization_msgs/msg/MarkerArray"


class Restamper:
    """Rewrites the header stamps of serialised messages (see the module docstring).

    Parameters
    ----------
    mapping : callable
        Recording time (ns since the epoch) -> the new clock's time (ns).
    """

    def __init__(self, mapping: Callable[[int], int]) -> None:
        self.mapping = mapping
        self._store = jazzy_typestore()
        self._has_header: dict[str, bool] = {}

    def has_header(self, msgtype: str) -> bool:
        """Whether messages of ``msgtype`` hold a ``std_msgs/Header`` at any depth.

        Raises
        ------
        RecordingError
            If ``msgtype`` is not a ROS 2 Jazzy message type.
        """
        known = self._has_header.get(msgtype)
        if known is None:
            known = self._has_header[msgtype] = self._contains_header(msgtype, set())
            if known and msgtype != MARKER_ARRAY_TYPE:
                self._store.get_msgdef(msgtype)  # its (de)serialiser generated now, not later
        return known

    def __call__(self, data: bytes, msgtype: str) -> bytes:
        """``data`` (CDR, a ``msgtype``) with its header stamps mapped; unchanged without one.

        Raises
        ------
        RecordingError
            If ``msgtype`` is unknown or ``data`` is not a ``msgtype`` in CDR.
        """
        if not self.has_header(msgtype):
            return data
        if msgtype == MARKER_ARRAY_TYPE:
            try:
                return restamp_markers(data, self.mapping)
            except ValueError as exc:
                raise RecordingError(f"restamp: {exc}") from exc
        try:
            message = self._store.deserialize_cdr(bytes(data), msgtype)
        except Exception as exc:  # rosbags raises several kinds for bad bytes
            raise RecordingError(f"restamp: not a {msgtype} in CDR ({exc})") from exc
        self._map_stamps(message)
        return bytes(self._store.serialize_cdr(message, msgtype))

    def _contains_header(self, msgtype: str, seen: set[str]) -> bool:
        if msgtype == HEADER_TYPE:
            return True
        if msgtype in seen:
            return False
        seen.add(msgtype)
        try:
            fields = self._store.fielddefs[msgtype][1]
        except KeyError:
            raise RecordingError(
                f"restamp: {msgtype} is not a ROS 2 Jazzy message type"
            ) from None
        return any(self._contains_header(name, seen) for name in _nested_types(fields))

    def _map_stamps(self, message: Any) -> None:
        if getattr(message, "__msgtype__", "") == HEADER_TYPE:
            stamp = message.stamp
            ns = stamp.sec * 1_000_000_000 + stamp.nanosec
            if ns:
                stamp.sec, stamp.nanosec = divmod(int(self.mapping(ns)), 1_000_000_000)
            return
        for name in getattr(message, "__dataclass_fields__", ()):
            value = getattr(message, name)
            if hasattr(value, "__msgtype__"):
                self._map_stamps(value)
            elif isinstance(value, list):
                for item in value:
                    if hasattr(item, "__msgtype__"):
                        self._map_stamps(item)


def _nested_types(fields: list[Any]) -> list[str]:
    """The message type names in a rosbags field definition list (arrays' elements too)."""
    names = []
    for _name, node in fields:
        while node[0] in (Nodetype.ARRAY, Nodetype.SEQUENCE):  # (element node, length)
            node = node[1][0]
        if node[0] == Nodetype.NAME:
            names.append(node[1])
    return names
