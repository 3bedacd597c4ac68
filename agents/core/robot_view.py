"""What drivers, result writers and tests read of a robot core: read-only aliases of its components' state."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from trustpatrol.agents.core.kinematics import Pose2D
    from trustpatrol.agents.core.patrol import Patrol
    from trustpatrol.agents.core.performance import PerformanceModel
    from trustpatrol.agents.core.poses import PoseSampler
    from trustpatrol.common.model.owners import OwnerTable
    from trustpatrol.common.model.route import Route

__all__ = ["RobotView"]


class RobotView:
    """The base of :class:`~agents.core.robot_core.RobotCore`: the state it exposes, under stable names."""

    robot_id: str
    patrol: Patrol
    poses: PoseSampler
    performance: PerformanceModel
    owner_table: OwnerTable

    @property
    def node_id(self) -> str:
        return self.robot_id

    @property
    def nodes(self) -> tuple[int, ...]:
        """The robot's current nodes in route order."""
        return self.patrol.route.order

    @property
    def route(self) -> Route:
        return self.patrol.route

    @property
    def pose(self) -> Pose2D:
        """Where the robot stands (at its last arrival while a leg is under way)."""
        return self.patrol.pose

    @property
    def target(self) -> int | None:
        return self.patrol.target

    @property
    def visit_log(self) -> list[tuple[float, int]]:
        """Ground truth: (t, node) of every visit."""
        return self.patrol.visit_log

    @property
    def assignment_log(self) -> list[tuple[float, int, str]]:
        """(t, node, change) of every route change."""
        return self.patrol.assignment_log

    @property
    def trajectory(self) -> list[tuple[float, float, float, float]]:
        """(t, x, y, theta) of every pose sample."""
        return self.poses.trajectory

    @property
    def poses_batched(self) -> int:
        """Pose samples recorded without a message."""
        return self.poses.recorded_only

    @property
    def speed_log(self) -> list[tuple[float, float]]:
        """(t, max speed) of the start and every speed draw."""
        return self.performance.speed_log

    @property
    def assignment_version(self) -> int:
        """The latest Assignment's version (-1: none yet)."""
        return self.owner_table.version
