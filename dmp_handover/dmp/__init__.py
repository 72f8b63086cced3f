"""The DMP core: pure numpy/scipy, no ROS (docs/dmp.md).

One module per concept: :mod:`.phase` (canonical system, eq 4), :mod:`.basis` (Gaussian basis
and forcing term, eq 2, 3, 8), :mod:`.weighting` (eq 9 and Fig 4), :mod:`.formulations`
(eq 1, 5, 7, 11), :mod:`.learning` (derivatives and least squares, eq 6, 10),
:mod:`.integrator` (RK4 steps, online integrator), :mod:`.goal_velocity` (causal estimate of
the goal's velocity), :mod:`.model` (the :class:`DMP`), :mod:`.io` (YAML).

>>> import numpy as np
>>> from dmp_handover.dmp import DMP
>>> t = np.linspace(0.0, 1.0, 200)
>>> dmp = DMP.learn(t, np.sin(t), formulation="decoupled")
>>> dmp.rollout(t, goal=1.5).shape
(200,)
"""

from dmp_handover.dmp.goal_velocity import GoalVelocityEstimator
from dmp_handover.dmp.integrator import DMPIntegrator
from dmp_handover.dmp.model import DMP
from dmp_handover.dmp.parameters import FORMULATION_NAMES
from dmp_handover.dmp.phase import CanonicalSystem, phase
from dmp_handover.dmp.weighting import bio_goal_weight, goal_weight

__all__ = [
    "DMP",
    "FORMULATION_NAMES",
    "CanonicalSystem",
    "DMPIntegrator",
    "GoalVelocityEstimator",
    "bio_goal_weight",
    "goal_weight",
    "phase",
]
