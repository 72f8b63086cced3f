"""The KUKA LWR 4+: URDF model (Pinocchio), forward and inverse kinematics (no ROS import).

``LwrKinematics`` is the public face: ``forward(q)``, ``solve(...)`` (control loop),
``inverse(...)`` (off-line), limits, ``handover_rotation(direction)``, ``ready_posture()``.
"""

from dmp_handover.kinematics.ik import IkResult, TaskPriorityIk
from dmp_handover.kinematics.lwr import (
    BASE_FRAME,
    JOINT_NAMES,
    READY_POSTURE,
    TOOL_FRAME,
    URDF_PATH,
    LwrKinematics,
)

__all__ = [
    "BASE_FRAME",
    "JOINT_NAMES",
    "READY_POSTURE",
    "TOOL_FRAME",
    "URDF_PATH",
    "IkResult",
    "LwrKinematics",
    "TaskPriorityIk",
]
