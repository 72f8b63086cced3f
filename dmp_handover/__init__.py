"""dmp_handover: human-robot object handover with Dynamic Movement Primitives.

Implements Prada, Remazeilles, Koene and Endo, "Dynamic Movement Primitives for Human Robot
interaction": the original (eq 1-4), bio-inspired (eq 5) and decoupled DMP (eq 7-11), the
paper's motion-capture experiment, and a ROS 2 graph driving a KUKA LWR 4+.

Layers (lower never imports higher): ``dmp`` (pure numerics) → ``kinematics``, ``recordings``,
``perception`` → ``experiment`` → ``nodes`` → ``orchestration`` → ``cli``.
"""

__version__ = "0.1.0"
