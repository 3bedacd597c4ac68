"""Pure robot cores: kinematics, the patrol robot's components and its local neighbour monitor (no I/O, no clock)."""

from __future__ import annotations

from trustpatrol.agents.core.kinematics import DWELL_ANGLE, KinematicsError, Leg, Pose2D, plan_leg, spin_leg
from trustpatrol.agents.core.local_monitor import LocalMonitor, LocalMonitorError
from trustpatrol.agents.core.local_step import Observation, StepDecision, StepInput, local_step
from trustpatrol.agents.core.robot_core import RobotCore, RobotCoreError

__all__ = [
    "DWELL_ANGLE",
    "KinematicsError",
    "Leg",
    "LocalMonitor",
    "LocalMonitorError",
    "Observation",
    "Pose2D",
    "RobotCore",
    "RobotCoreError",
    "StepDecision",
    "StepInput",
    "local_step",
    "plan_leg",
    "spin_leg",
]
