"""The joint markers of a ``visualization_msgs/MarkerArray`` read from its CDR bytes
(:func:`dmp_handover.recordings.marker_cdr.walk_markers`), for ``skeleton_adapter``."""

from __future__ import annotations

from dmp_handover.perception import JointMarker
from dmp_handover.recordings.marker_cdr import walk_markers

#: ``Marker.action`` of a marker that adds (or modifies) a joint.
ADD = 0


def read_joint_markers(data: bytes) -> list[JointMarker]:
    """The markers of a serialised ``MarkerArray`` whose action is ADD, as :class:`JointMarker`.

    Parameters
    ----------
    data : bytes
        The message as DDS delivers it: a 4-byte encapsulation header (CDR, little or big
        endian), then the payload.

    Returns
    -------
    list of JointMarker
        In message order; a marker's ``stamp_ns`` is its header's stamp.

    Raises
    ------
    ValueError
        If ``data`` is not a MarkerArray in CDR (truncated, an unknown encapsulation, a string
        that is not UTF-8).
    """
    return [JointMarker(marker_id, frame_id, stamp_ns, position, orientation)
            for _o, stamp_ns, frame_id, marker_id, action, position, orientation, _t
            in walk_markers(data) if action == ADD]  # fmt: skip
