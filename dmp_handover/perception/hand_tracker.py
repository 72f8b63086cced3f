"""The partner's hand from the skeleton stream: select, transform, filter, and track loss.

:class:`HandTracker` is everything ``skeleton_adapter`` does between a message and a published
pose, without ROS: the node converts markers in and poses out.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from dmp_handover.perception.one_euro import OneEuroFilter
from dmp_handover.perception.skeleton import (
    HANDS,
    JointMarker,
    body_reference_point,
    parse_body_markers,
    select_partner,
)
from dmp_handover.recordings.azure_kinect import CAMERA_FRAME
from dmp_handover.transforms import Transform

__all__ = ["HandTracker", "HandUpdate"]

_IDENTITY_XYZW = (0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True)
class HandUpdate:
    """What one skeleton message produced.

    ``position`` (3,) is the filtered hand in the output frame, or None (nothing to publish);
    ``raw_position`` the unfiltered one; ``stamp_ns`` the hand marker's stamp; ``orientation``
    ``[x, y, z, w]`` in the output frame; ``events`` human-readable state changes to log once
    (acquired, lost, switched, time jumped back); ``rejected`` dropped markers by reason.
    """

    position: NDArray[np.float64] | None = None
    raw_position: NDArray[np.float64] | None = None
    stamp_ns: int | None = None
    orientation: tuple[float, float, float, float] = _IDENTITY_XYZW
    body_id: int | None = None
    events: tuple[str, ...] = ()
    rejected: Counter[str] = field(default_factory=Counter)


class HandTracker:
    """Select the partner's hand in each skeleton message and filter it in the robot's frame.

    Per message: validate the markers (:func:`parse_body_markers`), express each body's
    reference point in the robot frame, pick the partner (:func:`select_partner`: a fixed body
    id or the nearest with hysteresis), take its hand, transform it,

    .. math::

        p_{base} = R_{cam} \\, p_{cam} + t_{cam},

    and filter it (:class:`OneEuroFilter`). Tracking loss: if the hand has not been seen for
    more than ``timeout_s`` (message time), the tracker declares it lost once, resets the filter
    and forgets the partner; it publishes nothing until the hand is back. A message time earlier
    than the last one (a looping replay) resets the same way instead of filtering with a
    negative dt.

    Parameters
    ----------
    camera_in_base : Transform
        Pose of the camera frame in the output frame (``T_base_camera``).
    hand : {"right", "left"}
    body_id : int
        Fixed partner id, or -1 for the body nearest the robot.
    min_cutoff, beta, d_cutoff : float
        One Euro filter parameters (Hz, Hz·s/m, Hz).
    timeout_s : float
        Time without the hand after which tracking is lost, seconds (> 0).
    switch_margin_m : float
        Hysteresis of the nearest-body selection, metres (>= 0).
    camera_frame : str
        The frame the markers must be in.
    use_marker_orientation : bool
        Publish the hand marker's orientation (rotated into the output frame) instead of the
        identity.

    Raises
    ------
    ValueError
        If a parameter is out of range.
    """

    def __init__(
        self,
        camera_in_base: Transform,
        hand: str = "right",
        body_id: int = -1,
        min_cutoff: float = 1.0,
        beta: float = 0.0,
        d_cutoff: float = 1.0,
        timeout_s: float = 0.5,
        switch_margin_m: float = 0.2,
        camera_frame: str = CAMERA_FRAME,
        use_marker_orientation: bool = False,
    ) -> None:
        self.filter = OneEuroFilter(min_cutoff, beta, d_cutoff)
        self.configure(
            camera_in_base=camera_in_base,
            hand=hand,
            body_id=body_id,
            timeout_s=timeout_s,
            switch_margin_m=switch_margin_m,
            camera_frame=camera_frame,
            use_marker_orientation=use_marker_orientation,
        )
        self._partner: int | None = None
        self._last_seen_s: float | None = None
        self._last_time_s: float | None = None
        self._tracking = False

    def configure(
        self,
        camera_in_base: Transform | None = None,
        hand: str | None = None,
        body_id: int | None = None,
        timeout_s: float | None = None,
        switch_margin_m: float | None = None,
        camera_frame: str | None = None,
        use_marker_orientation: bool | None = None,
    ) -> None:
        """Change parameters (None keeps a value); a change of what is tracked resets the filter.

        Raises
        ------
        ValueError
            If a value is out of range (nothing is changed then).
        """
        if camera_in_base is not None and not isinstance(camera_in_base, Transform):
            raise ValueError("camera_in_base: expected a Transform")
        if hand is not None and hand not in HANDS:
            raise ValueError(f"hand: expected one of {sorted(HANDS)}, got {hand!r}")
        if body_id is not None and int(body_id) < -1:
            raise ValueError(f"body_id: expected -1 (nearest) or an id >= 0, got {body_id}")
        if timeout_s is not None and not (math.isfinite(timeout_s) and timeout_s > 0.0):
            raise ValueError(f"timeout_s: must be a finite value > 0, got {timeout_s}")
        if switch_margin_m is not None and not (
            math.isfinite(switch_margin_m) and switch_margin_m >= 0.0
        ):
            raise ValueError(f"switch_margin_m: must be a finite value >= 0, got {switch_margin_m}")
        if camera_frame is not None and not camera_frame.strip("/"):
            raise ValueError("camera_frame: must not be empty")
        changes_target = any(v is not None for v in (camera_in_base, hand, body_id, camera_frame))
        if camera_in_base is not None:
            self.camera_in_base = camera_in_base
        if hand is not None:
            self.hand = hand
        if body_id is not None:
            self.body_id = int(body_id)
        if timeout_s is not None:
            self.timeout_s = float(timeout_s)
        if switch_margin_m is not None:
            self.switch_margin_m = float(switch_margin_m)
        if camera_frame is not None:
            self.camera_frame = camera_frame
        if use_marker_orientation is not None:
            self.use_marker_orientation = bool(use_marker_orientation)
        if changes_target and hasattr(self, "_tracking"):
            self.reset()

    @property
    def tracking(self) -> bool:
        """Whether the partner's hand is currently tracked (seen within the timeout)."""
        return self._tracking

    @property
    def partner(self) -> int | None:
        """The selected partner's body id, or None."""
        return self._partner

    def reset(self) -> None:
        """Forget the filter state, the partner and the timing (as after a loss)."""
        self.filter.reset()
        self._partner = None
        self._last_seen_s = None
        self._last_time_s = None
        self._tracking = False

    def lose(self) -> bool:
        """Declare the hand lost (e.g. no message at all for ``timeout_s``).

        Returns True if it was being tracked (the caller logs the loss once).
        """
        was_tracking = self._tracking
        last_time = self._last_time_s
        self.reset()
        self._last_time_s = last_time
        return was_tracking

    def update(self, markers: Iterable[JointMarker], receipt_ns: int | None = None) -> HandUpdate:
        """Process one skeleton message; never raises on message content.

        Parameters
        ----------
        markers : iterable of JointMarker
            The message's markers. The hand marker's ``stamp_ns`` is the sample time; a zero
            stamp is replaced by ``receipt_ns``.
        receipt_ns : int, optional
            When the message arrived (the node clock), used for unset stamps.

        Returns
        -------
        HandUpdate
        """
        parsed = parse_body_markers(markers, self.camera_frame)
        events: list[str] = []
        hand_joint = HANDS[self.hand]
        references = {
            body: self.camera_in_base.apply(
                body_reference_point({j: tj.position for j, tj in joints.items()})
            )
            for body, joints in parsed.bodies.items()
        }
        partner = select_partner(references, self._partner, self.body_id, self.switch_margin_m)
        joint = None if partner is None else parsed.bodies[partner].get(hand_joint)
        if joint is None:
            self._expire_by(self._latest_stamp_s(parsed, receipt_ns), events)
            return HandUpdate(body_id=partner, events=tuple(events), rejected=parsed.rejected)

        stamp_ns = joint.stamp_ns if joint.stamp_ns > 0 else int(receipt_ns or 0)
        t = stamp_ns * 1e-9
        if self._last_time_s is not None and t < self._last_time_s:
            events.append(
                f"time jumped back by {self._last_time_s - t:.3f} s: filter and tracking reset"
            )
            self.reset()
        self._expire_by(t, events)
        if partner != self._partner:
            if self._partner is not None:
                events.append(f"partner switched from body {self._partner} to body {partner}")
                self.filter.reset()
            self._partner = partner
        if not self._tracking:
            events.append(f"tracking the {self.hand} hand of body {partner}")
            self.filter.reset()
        raw = self.camera_in_base.apply(joint.position)
        position = self.filter.filter(t, raw)
        self._tracking = True
        self._last_seen_s = t
        self._last_time_s = t
        orientation = _IDENTITY_XYZW
        if self.use_marker_orientation:
            try:
                q = self.camera_in_base.apply_rotation(joint.orientation)
                orientation = (float(q[0]), float(q[1]), float(q[2]), float(q[3]))
            except ValueError:
                parsed.rejected["invalid orientation (identity used)"] += 1
        return HandUpdate(
            position=position,
            raw_position=raw,
            stamp_ns=stamp_ns,
            orientation=orientation,
            body_id=partner,
            events=tuple(events),
            rejected=parsed.rejected,
        )

    @staticmethod
    def _latest_stamp_s(parsed, receipt_ns: int | None) -> float | None:
        stamps = [
            tj.stamp_ns
            for joints in parsed.bodies.values()
            for tj in joints.values()
            if tj.stamp_ns > 0
        ]
        if stamps:
            return max(stamps) * 1e-9
        return None if not receipt_ns else receipt_ns * 1e-9

    def _expire_by(self, t: float | None, events: list[str]) -> None:
        """Declare the hand lost if it has not been seen for more than the timeout at ``t``."""
        if t is None or not self._tracking or self._last_seen_s is None:
            return
        if t < self._last_seen_s:
            return  # a jump back is handled when the hand is next seen
        if t - self._last_seen_s > self.timeout_s:
            events.append(
                f"lost the {self.hand} hand of body {self._partner} "
                f"(not seen for {t - self._last_seen_s:.2f} s > timeout {self.timeout_s} s)"
            )
            self.lose()
