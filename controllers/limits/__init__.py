"""Inequalities of the joint-velocity QP, one limit per file (mink's ``limits/`` layout).

Each limit turns the current robot state into constraints on the joint velocity q̇ [rad/s] for one control
period: box bounds ``lb ≤ q̇ ≤ ub`` or rows ``G q̇ ≤ h``. See :class:`controllers.limits.base.Limit`.
"""

from controllers.limits.base import Constraint, Limit, QPContext
from controllers.limits.force import ForceLimit
from controllers.limits.joint_position import JointPositionLimit
from controllers.limits.joint_velocity import JointVelocityLimit

__all__ = ["Constraint", "Limit", "QPContext", "ForceLimit", "JointPositionLimit", "JointVelocityLimit"]
