"""A kinematic model of a human-human handover, evaluated in closed form at any time.

Two people stand facing each other in the ``mocap`` frame (origin on the floor between them,
x from the giver to the receiver, z up, REP 103). The giver carries an object to the exchange
site with a minimum-jerk reach; the receiver starts later, reaches feed-forward toward its
initial guess of the site and corrects the reach toward where the giver's hand goes, as seen
with a visual latency. Both arms are two-segment chains of fixed, anthropometric lengths whose
elbow follows from the hand and the shoulder (a swivel-angle redundancy choice); the trunk
leans forward when the site is far. :class:`HandoverModel` gives every point of both bodies at
any time (no sampling, no noise: :mod:`dmp_handover.recordings.sensors` adds those).

Parameters and their sources are tabulated in ``docs/recordings.md``.

References
----------
.. [FH85] T. Flash, N. Hogan, "The coordination of arm movements: an experimentally confirmed
   mathematical model", J. Neurosci. 5(7), 1985 (minimum-jerk hand paths).
.. [FH91] T. Flash, E. Henis, "Arm trajectory modifications during reaching towards visual
   targets", J. Cogn. Neurosci. 3(3), 1991 (corrections as superposed minimum-jerk units).
.. [E10] D. Elliott et al., "Goal-directed aiming: two components but multiple processes",
   Psychol. Bull. 136(6), 2010 (feed-forward onset, visual feedback corrections, ~100 ms).
.. [W09] D. A. Winter, "Biomechanics and Motor Control of Human Movement", 4th ed., Wiley 2009,
   segment lengths as fractions of body height (after Drillis & Contini).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
from scipy.spatial.transform import Rotation

from dmp_handover.recordings.azure_kinect import JOINT_COUNT, JOINT_INDEX

# --- anthropometry, fractions of body height H (Winter 2009, Fig. 4.1, after Drillis & Contini)
SHOULDER_HEIGHT = 0.818  # acromion height
SHOULDER_HALF_WIDTH = 0.129  # half the biacromial breadth (0.259 H)
UPPER_ARM = 0.186  # shoulder to elbow
FOREARM = 0.146  # elbow to wrist
HAND = 0.108  # wrist to finger tip
PALM_FRACTION = 0.35  # grasp point (palm centre) along the hand, wrist = 0, finger tip = 1
HIP_HEIGHT = 0.530  # greater trochanter ~ hip joint centre
HIP_HALF_WIDTH = 0.055  # hip joint centres (half of ~0.11 H)
KNEE_HEIGHT = 0.285
ANKLE_HEIGHT = 0.039
FOOT_FORWARD = 0.10  # ankle to forefoot (foot length 0.152 H)
CHIN_HEIGHT = 0.870
HEAD_CENTRE_HEIGHT = 0.935
NAVEL_HEIGHT = 0.600
CHEST_HEIGHT = 0.720

CONTACT_MARGIN = 0.005  # palms this close to their holding distance: the hands have met
MAX_EXTENSION = 0.96  # |shoulder-hand| / arm length held at the exchange (elbow not locked)

_DOWN = np.array([0.0, 0.0, -1.0])
_UP = np.array([0.0, 0.0, 1.0])


def minimum_jerk(tau: np.ndarray | float) -> np.ndarray:
    """Normalised minimum-jerk position profile [FH85]_.

    .. math::

        s(\\tau) = 10\\tau^3 - 15\\tau^4 + 6\\tau^5, \\qquad \\tau = \\mathrm{clip}(\\tau, 0, 1)

    Zero velocity and acceleration at both ends; bell-shaped speed peaking at
    :math:`\\dot s(1/2) = 1.875` (per unit time). Constant 0 before and 1 after.

    Parameters
    ----------
    tau : float or ndarray
        Normalised time ``(t - t0) / T``.

    Returns
    -------
    ndarray
        ``s`` with the shape of ``tau``.
    """
    x = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    return x**3 * (10.0 + x * (-15.0 + 6.0 * x))


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _rotate(v: np.ndarray, axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues rotation of vectors ``v`` (N, 3) about unit ``axis`` (3,) by ``angle`` (N,)."""
    c = np.cos(angle)[:, None]
    s = np.sin(angle)[:, None]
    return v * c + np.cross(axis, v) * s + axis * (v @ axis)[:, None] * (1.0 - c)


@dataclass(frozen=True)
class PersonParameters:
    """One partner: body size, where they stand, and how their right arm moves.

    Attributes
    ----------
    height : float
        Body height H, m.
    base : tuple of float
        Floor point under the pelvis, ``(x, y)`` in ``mocap``, m.
    yaw : float
        Heading (facing direction) about z, rad: about 0 for the giver, about pi for the receiver.
    rest_flexion, rest_abduction, rest_elbow, rest_rotation : float
        Resting right-arm posture, rad: shoulder flexion (forward), abduction (outward), elbow
        flexion, humeral internal rotation (hand toward the midline).
    exchange_swivel : float
        Elbow swivel at the end of the reach relative to the natural down-back-out elbow, rad.
    base_lean : float
        Trunk flexion added to what the reach needs, rad.
    sway_amplitude : float
        Postural sway of the body, m (each of the three components).
    sway_frequency : tuple of float
        Sway component frequencies, Hz.
    sway_phase : tuple of float
        Phases, rad: three for the forward and three for the lateral direction.
    """

    height: float
    base: tuple[float, float]
    yaw: float
    rest_flexion: float
    rest_abduction: float
    rest_elbow: float
    rest_rotation: float
    exchange_swivel: float
    base_lean: float
    sway_amplitude: float = 0.001
    sway_frequency: tuple[float, float, float] = (0.15, 0.31, 0.53)
    sway_phase: tuple[float, float, float, float, float, float] = (0.0,) * 6

    @cached_property
    def forward(self) -> np.ndarray:
        """Facing direction (horizontal unit vector)."""
        return np.array([np.cos(self.yaw), np.sin(self.yaw), 0.0])

    @cached_property
    def left(self) -> np.ndarray:
        """The person's left (z cross forward)."""
        return np.cross(_UP, self.forward)

    @property
    def base3(self) -> np.ndarray:
        """The base point on the floor, (3,)."""
        return np.array([self.base[0], self.base[1], 0.0])

    @property
    def upper_arm(self) -> float:
        """Shoulder to elbow, m."""
        return UPPER_ARM * self.height

    @property
    def forearm(self) -> float:
        """Elbow to wrist, m."""
        return FOREARM * self.height

    @property
    def hand(self) -> float:
        """Wrist to finger tip, m."""
        return HAND * self.height

    @property
    def forearm_to_palm(self) -> float:
        """Elbow to the palm centre (grasp point) with a straight wrist, m."""
        return self.forearm + PALM_FRACTION * self.hand

    @property
    def arm_length(self) -> float:
        """Shoulder to palm centre with the elbow straight, m."""
        return self.upper_arm + self.forearm_to_palm

    @cached_property
    def pivot(self) -> np.ndarray:
        """Trunk-lean pivot (hip joint height above the base), (3,)."""
        return self.base3 + HIP_HEIGHT * self.height * _UP

    @cached_property
    def rest_shoulder(self) -> np.ndarray:
        """Right shoulder joint centre standing upright, (3,)."""
        h = self.height
        return self.base3 + SHOULDER_HEIGHT * h * _UP - SHOULDER_HALF_WIDTH * h * self.left

    def rest_arm(self) -> tuple[np.ndarray, np.ndarray]:
        """Elbow and palm centre of the resting right arm (forward kinematics), two (3,)."""
        f, left = self.forward, self.left
        a, b = self.rest_flexion, self.rest_abduction
        d_u = np.cos(b) * (-np.cos(a) * _UP + np.sin(a) * f) - np.sin(b) * left
        k = _unit(f - (f @ d_u) * d_u)  # flexion direction: forward, orthogonal to the upper arm
        k = np.cos(self.rest_rotation) * k - np.sin(self.rest_rotation) * np.cross(d_u, k)
        d_f = np.cos(self.rest_elbow) * d_u + np.sin(self.rest_elbow) * k
        elbow = self.rest_shoulder + self.upper_arm * d_u
        return elbow, elbow + self.forearm_to_palm * d_f

    def sway(self, t: np.ndarray) -> np.ndarray:
        """Postural sway displacement of the body at times ``t``, (N, 3)."""
        t = np.asarray(t, dtype=float)
        fw = np.zeros_like(t)
        lat = np.zeros_like(t)
        for k, freq in enumerate(self.sway_frequency):
            fw += np.sin(2 * np.pi * freq * t + self.sway_phase[k])
            lat += np.sin(2 * np.pi * freq * t + self.sway_phase[3 + k])
        return self.sway_amplitude * (fw[:, None] * self.forward + 0.6 * lat[:, None] * self.left)


@dataclass(frozen=True)
class HandoverParameters:
    """Timing and geometry of one handover. Times in seconds from the start of the sequence.

    Attributes
    ----------
    giver, receiver : PersonParameters
    exchange_site : tuple of float
        Final exchange site (the object's centre when both hold it), m in ``mocap``.
    initial_site : tuple of float
        Where the giver first heads; equal to ``exchange_site`` unless the giver changes it.
    site_change_time : float or None
        Start of the giver's correction toward ``exchange_site`` (double step), s.
    site_change_duration : float
        Duration of that correction, s.
    grasp_gap : float
        Distance between the two palm centres holding the object, m (along x).
    giver_onset, giver_duration : float
        Start and duration of the giver's primary reach, s.
    receiver_lag : float
        Receiver's onset after the giver's, s.
    receiver_duration : float
        Duration of the receiver's feed-forward reach, s.
    receiver_guess : tuple of float
        The receiver's initial guess of the exchange site (object centre), m.
    visual_latency : float
        Delay with which the receiver sees the giver's hand, s.
    transfer_duration : float
        Both hold the object, s; the pair of hands drifts by ``transfer_drift`` meanwhile.
    transfer_drift : tuple of float
        Common displacement of both hands during the transfer, m.
    tail_duration : float
        Stillness after the transfer until the end of the sequence, s.
    """

    giver: PersonParameters
    receiver: PersonParameters
    exchange_site: tuple[float, float, float]
    initial_site: tuple[float, float, float]
    site_change_time: float | None
    site_change_duration: float
    grasp_gap: float
    giver_onset: float
    giver_duration: float
    receiver_lag: float
    receiver_duration: float
    receiver_guess: tuple[float, float, float]
    visual_latency: float
    transfer_duration: float
    transfer_drift: tuple[float, float, float]
    tail_duration: float

    @property
    def receiver_onset(self) -> float:
        """Start of the receiver's reach, s."""
        return self.giver_onset + self.receiver_lag


@dataclass(frozen=True)
class ArmState:
    """Right-arm points and segment frames at N times (all (N, 3) or (N, 3, 3)).

    Frames are rotation matrices whose first column points along the segment (shoulder to elbow
    for ``upper_arm_frame``; elbow to hand for ``forearm_frame``, also the hand's with a straight
    wrist) and whose second column is the normal of the arm's plane.
    """

    shoulder: np.ndarray
    elbow: np.ndarray
    wrist: np.ndarray
    palm: np.ndarray
    upper_arm_frame: np.ndarray
    forearm_frame: np.ndarray
    trunk_lean: np.ndarray = field(repr=False)


class HandoverModel:
    """Continuous-time kinematics of a handover (see the module docstring).

    Parameters
    ----------
    params : HandoverParameters

    Notes
    -----
    The giver's palm follows a minimum-jerk reach to the site [FH85]_, plus, when the giver
    changes the site, a second minimum-jerk unit superposed on the first [FH91]_:

    .. math::

        p_g(t) = p_{g,0} + (G_1 - p_{g,0})\\, s\\!\\left(\\tfrac{t - t_g}{T_g}\\right)
                 + (G_2 - G_1)\\, s\\!\\left(\\tfrac{t - t_c}{T_c}\\right)

    The receiver's palm is a feed-forward minimum-jerk reach whose end point moves from its
    initial guess :math:`\\hat E_0` to the site the giver's hand is heading to, weighted by how
    far the giver has come, both seen with the visual latency :math:`\\delta` [E10]_:

    .. math::

        \\hat E(t) = \\hat E_0 + \\big(E_{seen}(t) - \\hat E_0\\big)\\,
                     s\\!\\left(\\tfrac{t - \\delta - t_g}{T_g}\\right),\\quad
        p_r(t) = p_{r,0} + \\big(\\hat E(t) + \\tfrac{\\gamma}{2}\\hat x - p_{r,0}\\big)\\,
                 s\\!\\left(\\tfrac{t - t_r}{T_r}\\right)

    with :math:`E_{seen}(t) = E_1 + (E_2 - E_1) s((t - \\delta - t_c)/T_c)` and :math:`\\gamma`
    the grasp gap. After the exchange time both palms drift together during the transfer.
    """

    def __init__(self, params: HandoverParameters) -> None:
        self.params = params
        g, r = params.giver, params.receiver
        axis = r.base3 - g.base3
        self.pair_axis = axis / np.linalg.norm(axis)  # giver -> receiver, horizontal
        half_gap = 0.5 * params.grasp_gap * self.pair_axis
        self._site1 = np.asarray(params.initial_site, dtype=float)
        self._site2 = np.asarray(params.exchange_site, dtype=float)
        self._guess = np.asarray(params.receiver_guess, dtype=float)
        self._half_gap = half_gap
        self._rest = {"giver": g.rest_arm(), "receiver": r.rest_arm()}
        self._lean = {
            "giver": self._required_lean(g, self._site2 - half_gap),
            "receiver": self._required_lean(r, self._site2 + half_gap),
        }
        self._transfer_start = np.inf
        self.exchange_time = self._find_exchange_time()
        self._transfer_start = self.exchange_time

    # ----------------------------------------------------------------- timing
    @property
    def end_time(self) -> float:
        """End of the sequence, s."""
        p = self.params
        return self.exchange_time + p.transfer_duration + p.tail_duration

    def person(self, subject: str) -> PersonParameters:
        """The parameters of ``"giver"`` or ``"receiver"``."""
        if subject not in ("giver", "receiver"):
            raise ValueError(f"subject: expected 'giver' or 'receiver', got {subject!r}")
        return self.params.giver if subject == "giver" else self.params.receiver

    def _primary(self, subject: str, t: np.ndarray) -> np.ndarray:
        p = self.params
        if subject == "giver":
            return minimum_jerk((t - p.giver_onset) / p.giver_duration)
        return minimum_jerk((t - p.receiver_onset) / p.receiver_duration)

    # ----------------------------------------------------------------- palms
    def _site_progress(self, t: np.ndarray) -> np.ndarray:
        p = self.params
        if p.site_change_time is None:
            return np.zeros_like(t)
        return minimum_jerk((t - p.site_change_time) / p.site_change_duration)

    def _drift(self, t: np.ndarray) -> np.ndarray:
        p = self.params
        progress = minimum_jerk((t - self._transfer_start) / p.transfer_duration)
        return progress[:, None] * np.asarray(p.transfer_drift, dtype=float)

    def receiver_estimate(self, t: np.ndarray) -> np.ndarray:
        """The receiver's estimate of the exchange site (object centre) at ``t``, (N, 3)."""
        p = self.params
        t = np.asarray(t, dtype=float)
        seen = self._site1 + self._site_progress(t - p.visual_latency)[:, None] * (
            self._site2 - self._site1
        )
        weight = minimum_jerk((t - p.visual_latency - p.giver_onset) / p.giver_duration)
        return self._guess + weight[:, None] * (seen - self._guess)

    def palm(self, subject: str, t: np.ndarray) -> np.ndarray:
        """Centre of the right palm (the grasp point) at times ``t``, (N, 3) in ``mocap``."""
        t = np.asarray(t, dtype=float)
        person = self.person(subject)
        rest = self._rest[subject][1]
        primary = self._primary(subject, t)[:, None]
        if subject == "giver":
            target1 = self._site1 - self._half_gap
            path = rest + (target1 - rest) * primary
            path = path + self._site_progress(t)[:, None] * (self._site2 - self._site1)
        else:
            target = self.receiver_estimate(t) + self._half_gap
            path = rest + (target - rest) * primary
        return path + self._drift(t) + person.sway(t)

    def _find_exchange_time(self) -> float:
        """First time the palms are within CONTACT_MARGIN of their holding distance (they meet)."""
        p = self.params
        horizon = (
            p.receiver_onset
            + p.receiver_duration
            + p.giver_duration
            + p.visual_latency
            + p.site_change_duration
            + 2.0
        )
        t = np.arange(p.receiver_onset, horizon, 0.001)
        gap = np.linalg.norm(self.palm("giver", t) - self.palm("receiver", t), axis=1)
        meet = np.nonzero(gap <= p.grasp_gap + CONTACT_MARGIN)[0]
        if meet.size == 0:
            raise ValueError("params: the hands never meet (receiver guess or timing)")
        return float(t[meet[0]])

    # ----------------------------------------------------------------- arms
    def _required_lean(self, person: PersonParameters, palm: np.ndarray) -> float:
        """Trunk flexion (rad) that brings ``palm`` within MAX_EXTENSION of the arm length."""
        reach = MAX_EXTENSION * person.arm_length
        angles = np.linspace(0.0, 0.7, 701)  # 0.001 rad steps up to 40 degrees
        shoulders = self._trunk_point(
            person, np.tile(person.rest_shoulder, (angles.size, 1)), angles
        )
        within = np.nonzero(np.linalg.norm(palm - shoulders, axis=1) <= reach)[0]
        needed = float(angles[within[0]]) if within.size else float(angles[-1])
        return needed + person.base_lean

    @staticmethod
    def _trunk_point(person: PersonParameters, point: np.ndarray, lean: np.ndarray) -> np.ndarray:
        """Upper-body points (N, 3) rotated forward about the hips by ``lean`` (N,)."""
        return person.pivot + _rotate(point - person.pivot, person.left, lean)

    def trunk_lean(self, subject: str, t: np.ndarray) -> np.ndarray:
        """Trunk flexion at ``t``, rad (N,): grows with the primary reach."""
        return self._lean[subject] * self._primary(subject, np.asarray(t, dtype=float))

    def arm(self, subject: str, t: np.ndarray) -> ArmState:
        """The right arm of ``subject`` at times ``t``.

        The elbow lies on the circle of points at the upper-arm length from the shoulder and the
        forearm length from the palm; the swivel angle on that circle, measured from the
        natural down-back-outward elbow, blends from the resting posture's to
        ``exchange_swivel`` with the primary reach.
        """
        t = np.asarray(t, dtype=float)
        person = self.person(subject)
        n_t = t.shape[0]
        lean = self.trunk_lean(subject, t)
        sway = person.sway(t)
        shoulder = self._trunk_point(person, np.tile(person.rest_shoulder, (n_t, 1)), lean) + sway
        palm = self.palm(subject, t)
        elbow = self._elbow(person, shoulder, palm, self._swivel(subject, person, t))
        forearm = (palm - elbow) / np.linalg.norm(palm - elbow, axis=1, keepdims=True)
        wrist = elbow + person.forearm * forearm
        upper = (elbow - shoulder) / np.linalg.norm(elbow - shoulder, axis=1, keepdims=True)
        normal = np.cross(upper, forearm)
        norm = np.linalg.norm(normal, axis=1, keepdims=True)
        straight = norm[:, 0] < 1e-6
        normal[straight] = person.left
        normal = normal / np.linalg.norm(normal, axis=1, keepdims=True)
        return ArmState(
            shoulder=shoulder,
            elbow=elbow,
            wrist=wrist,
            palm=palm,
            upper_arm_frame=_frame(upper, normal),
            forearm_frame=_frame(forearm, normal),
            trunk_lean=lean,
        )

    def _swivel_basis(
        self, person: PersonParameters, shoulder: np.ndarray, palm: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Circle of possible elbows: centre, radius and two in-plane unit vectors."""
        l1, l2 = person.upper_arm, person.forearm_to_palm
        offset = palm - shoulder
        dist = np.linalg.norm(offset, axis=1)
        dist = np.clip(dist, abs(l1 - l2) + 1e-3, 0.999 * (l1 + l2))
        n = offset / np.linalg.norm(offset, axis=1, keepdims=True)
        a = (l1**2 - l2**2 + dist**2) / (2.0 * dist)
        radius = np.sqrt(np.maximum(l1**2 - a**2, 0.0))
        centre = shoulder + a[:, None] * n
        reference = _unit(-_UP - person.forward - 0.6 * person.left)  # down, back, outward
        u = reference - (n @ reference)[:, None] * n
        u = u / np.linalg.norm(u, axis=1, keepdims=True)
        v = np.cross(n, u)
        return centre, radius, u, v

    def _elbow(
        self, person: PersonParameters, shoulder: np.ndarray, palm: np.ndarray, swivel: np.ndarray
    ) -> np.ndarray:
        centre, radius, u, v = self._swivel_basis(person, shoulder, palm)
        return centre + radius[:, None] * (
            np.cos(swivel)[:, None] * u + np.sin(swivel)[:, None] * v
        )

    @cached_property
    def _rest_swivel(self) -> dict[str, float]:
        angles = {}
        for subject in ("giver", "receiver"):
            person = self.person(subject)
            elbow, palm = self._rest[subject]
            centre, _, u, v = self._swivel_basis(person, person.rest_shoulder[None], palm[None])
            d = elbow - centre[0]
            angles[subject] = float(np.arctan2(d @ v[0], d @ u[0]))
        return angles

    def _swivel(self, subject: str, person: PersonParameters, t: np.ndarray) -> np.ndarray:
        rest = self._rest_swivel[subject]
        return rest + (person.exchange_swivel - rest) * self._primary(subject, t)

    # ----------------------------------------------------------------- whole body
    def skeleton(self, subject: str, t: np.ndarray) -> np.ndarray:
        """All 32 Azure Kinect joints of ``subject`` at ``t``, (N, 32, 3) in ``mocap``.

        The right arm is :meth:`arm`; the rest is a standing body of the same anthropometry
        (Winter's proportions) that leans with the trunk and sways, the left arm hanging.
        """
        t = np.asarray(t, dtype=float)
        person = self.person(subject)
        arm = self.arm(subject, t)
        n_t = t.shape[0]
        h = person.height
        f, left = person.forward, person.left
        base = person.base3
        sway = person.sway(t)
        lean = arm.trunk_lean
        joints = np.zeros((n_t, JOINT_COUNT, 3))

        def upper(point: np.ndarray) -> np.ndarray:
            return self._trunk_point(person, np.tile(point, (n_t, 1)), lean) + sway

        def fixed(point: np.ndarray, sway_share: float) -> np.ndarray:
            return np.tile(point, (n_t, 1)) + sway_share * sway

        j = JOINT_INDEX
        joints[:, j["PELVIS"]] = fixed(base + 0.55 * h * _UP, 1.0)
        joints[:, j["SPINE_NAVEL"]] = upper(base + NAVEL_HEIGHT * h * _UP + 0.01 * h * f)
        joints[:, j["SPINE_CHEST"]] = upper(base + CHEST_HEIGHT * h * _UP)
        joints[:, j["NECK"]] = upper(base + CHIN_HEIGHT * h * _UP - 0.01 * h * f)
        head = base + HEAD_CENTRE_HEIGHT * h * _UP
        joints[:, j["HEAD"]] = upper(head)
        joints[:, j["NOSE"]] = upper(head + 0.055 * h * f - 0.01 * h * _UP)
        joints[:, j["EYE_LEFT"]] = upper(head + 0.045 * h * f + 0.005 * h * _UP + 0.018 * h * left)
        joints[:, j["EYE_RIGHT"]] = upper(head + 0.045 * h * f + 0.005 * h * _UP - 0.018 * h * left)
        joints[:, j["EAR_LEFT"]] = upper(head - 0.005 * h * _UP + 0.045 * h * left)
        joints[:, j["EAR_RIGHT"]] = upper(head - 0.005 * h * _UP - 0.045 * h * left)
        clavicle = base + 0.80 * h * _UP + 0.01 * h * f
        joints[:, j["CLAVICLE_LEFT"]] = upper(clavicle + 0.05 * h * left)
        joints[:, j["CLAVICLE_RIGHT"]] = upper(clavicle - 0.05 * h * left)
        # left arm: mirror of a relaxed hanging arm, carried by the trunk
        l_shoulder = base + SHOULDER_HEIGHT * h * _UP + SHOULDER_HALF_WIDTH * h * left
        l_upper = _unit(-_UP + 0.08 * f + 0.10 * left)
        l_elbow = l_shoulder + person.upper_arm * l_upper
        l_fore = _unit(-_UP + 0.45 * f + 0.05 * left)
        l_wrist = l_elbow + person.forearm * l_fore
        joints[:, j["SHOULDER_LEFT"]] = upper(l_shoulder)
        joints[:, j["ELBOW_LEFT"]] = upper(l_elbow)
        joints[:, j["WRIST_LEFT"]] = upper(l_wrist)
        joints[:, j["HAND_LEFT"]] = upper(l_wrist + PALM_FRACTION * person.hand * l_fore)
        joints[:, j["HANDTIP_LEFT"]] = upper(l_wrist + 0.8 * person.hand * l_fore)
        joints[:, j["THUMB_LEFT"]] = upper(
            l_wrist + 0.45 * person.hand * l_fore + 0.25 * person.hand * f
        )
        # right arm: the arm model
        axis = arm.forearm_frame[:, :, 0]
        side = arm.forearm_frame[:, :, 1]
        joints[:, j["SHOULDER_RIGHT"]] = arm.shoulder
        joints[:, j["ELBOW_RIGHT"]] = arm.elbow
        joints[:, j["WRIST_RIGHT"]] = arm.wrist
        joints[:, j["HAND_RIGHT"]] = arm.palm
        joints[:, j["HANDTIP_RIGHT"]] = arm.wrist + 0.8 * person.hand * axis
        joints[:, j["THUMB_RIGHT"]] = (
            arm.wrist + 0.45 * person.hand * axis + 0.25 * person.hand * side
        )
        # legs: standing still, the knees taking part of the sway
        for name, sign in (("LEFT", 1.0), ("RIGHT", -1.0)):
            lateral = sign * HIP_HALF_WIDTH * h * left
            joints[:, j[f"HIP_{name}"]] = fixed(base + HIP_HEIGHT * h * _UP + lateral, 1.0)
            joints[:, j[f"KNEE_{name}"]] = fixed(
                base + KNEE_HEIGHT * h * _UP + lateral + 0.01 * h * f, 0.5
            )
            ankle = base + ANKLE_HEIGHT * h * _UP + lateral - 0.01 * h * f
            joints[:, j[f"ANKLE_{name}"]] = fixed(ankle, 0.0)
            joints[:, j[f"FOOT_{name}"]] = fixed(
                ankle + FOOT_FORWARD * h * f - 0.025 * h * _UP, 0.0
            )
        return joints

    def with_params(self, **changes: object) -> HandoverModel:
        """A model with some parameters replaced."""
        return HandoverModel(replace(self.params, **changes))


def _frame(axis: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) with columns ``axis``, ``normal``, ``axis x normal``."""
    third = np.cross(axis, normal)
    return np.stack([axis, normal, third], axis=2)


def rotation_to_quaternion(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(x, y, z, w)`` (N, 4) with ``w >= 0`` of rotation matrices (N, 3, 3)."""
    q = Rotation.from_matrix(np.asarray(rotation, dtype=float).reshape(-1, 3, 3)).as_quat()
    q[q[:, 3] < 0] *= -1.0
    return q
