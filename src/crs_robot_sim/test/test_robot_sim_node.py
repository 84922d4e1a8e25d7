"""robot_sim node in an isolated Context on a clock the test sets: integration, limits, stale and bad commands,
parameters validated as a whole."""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from rcl_interfaces.msg import Log
from rclpy.parameter import Parameter
from rclpy.time import Time
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from crs_common.ros import conversions as rc
from crs_common.ros.testing import NodeHarness
from crs_common.se3 import euler_to_T
from crs_robot_sim.kinematics import JOINT_NAMES, forward_kinematics
from crs_robot_sim.robot_sim_node import RobotSimNode

pytestmark = pytest.mark.ros
SIM = Parameter("use_sim_time", value=True)
_NAMES = itertools.count()


class Harness(NodeHarness[RobotSimNode]):
    """The node under test plus a probe node, one executor, and the simulated clock in the test's hands."""

    def __init__(self, overrides: list[Parameter]) -> None:
        # A node name of its own: rcl keeps one /rosout publisher per node name and process, and a "robot_sim" of
        # another test (an in-process graph's, freed later by the garbage collector) unregisters it when it
        # goes, after which this node's log lines, asserted on below, never reach /rosout (seen in random order).
        name = f"robot_sim_under_test_{next(_NAMES)}"
        super().__init__(
            lambda context: RobotSimNode(context=context, parameter_overrides=[SIM, *overrides],
                                         cli_args=["--ros-args", "-r", f"__node:={name}"]),
            [SIM],
        )
        self.joint_states: list[JointState] = []
        self.poses: list[Any] = []
        self.logs: list[str] = []
        self.probe.create_subscription(JointState, "/joint_states", self.joint_states.append, 10)
        from geometry_msgs.msg import PoseStamped

        self.probe.create_subscription(PoseStamped, "/camera/pose", self.poses.append, 10)
        self.probe.create_subscription(Log, "/rosout", lambda m: self.logs.append(m.msg), 100)
        self.commands = self.probe.create_publisher(Float64MultiArray, "/joint_velocity_controller/commands", 10)
        self.now_ns = 0
        assert self.spin_until(lambda: self.commands.get_subscription_count() == 1)

    def tick(self, n: int = 1) -> JointState:
        """Advance n control periods, waiting for each joint state."""
        period = round(1e9 / self.node.config.control_rate)
        for _ in range(n):
            self.now_ns += period
            for node in (self.node, self.probe):
                node.get_clock().set_ros_time_override(Time(nanoseconds=self.now_ns))
            n_js, n_pose = len(self.joint_states), len(self.poses)
            assert self.spin_until(lambda a=n_js, b=n_pose: len(self.joint_states) > a and len(self.poses) > b)
        return self.joint_states[-1]

    def command(self, values: list[float]) -> None:
        received = self.node.received["/joint_velocity_controller/commands"]
        self.commands.publish(Float64MultiArray(data=values))
        assert self.spin_until(lambda: self.node.received["/joint_velocity_controller/commands"] > received)


@pytest.fixture
def harness() -> Iterator[Harness]:
    h = Harness([Parameter("hand_eye", value=[0.01, 0.0, 0.05, 0.0, 0.0, 0.3])])
    yield h
    h.close()


def test_constant_command_integrates_and_publishes_the_camera_pose(harness: Harness) -> None:
    q0 = np.asarray(harness.tick().position)
    cmd = [0.1, 0.05, -0.2, 0.0, 0.3]
    harness.command(cmd)
    js = harness.tick(10)
    # Ten Euler steps of 10 ms with a constant rate: q = q0 + 0.1 s * qdot (no limit reached).
    np.testing.assert_allclose(js.position, q0 + 0.1 * np.asarray(cmd), atol=1e-12)
    np.testing.assert_allclose(js.velocity, cmd, atol=1e-9)
    assert list(js.name) == list(JOINT_NAMES)
    assert rc.stamp_to_ns(js.header.stamp) == harness.now_ns
    pose = harness.poses[-1]
    assert pose.header.frame_id == "base_link" and pose.header.stamp == js.header.stamp
    T_base_camera = rc.pose_stamped_to_T(pose)
    T_tool0_camera = euler_to_T([0.01, 0.0, 0.05, 0.0, 0.0, 0.3])
    np.testing.assert_allclose(T_base_camera, forward_kinematics(js.position) @ T_tool0_camera, atol=1e-12)


def test_velocity_and_joint_limits_are_enforced(harness: Harness) -> None:
    harness.tick()
    harness.command([5.0, 0.0, 0.0, 0.0, 0.0])  # 5 rad/s on the waist, limit 1 rad/s
    js = harness.tick(2)
    assert js.velocity[0] == pytest.approx(1.0)
    harness.command([0.0, -1.0, 0.0, 0.0, 0.0])  # shoulder toward its 0 rad limit (starts at 0.2 rad)
    for _ in range(40):
        js = harness.tick()
        harness.command([0.0, -1.0, 0.0, 0.0, 0.0])  # keep the command fresh
    assert js.position[1] == 0.0 and js.velocity[1] == 0.0


def test_stale_command_stops_the_arm(harness: Harness) -> None:
    harness.tick()
    harness.command([0.2, 0.0, 0.0, 0.0, 0.0])
    moving = harness.tick()
    assert moving.velocity[0] == pytest.approx(0.2)
    timeout = harness.node.get_parameter("command_timeout").value
    ticks = 0
    while harness.tick().velocity[0] != 0.0:
        ticks += 1
        assert ticks < 100
    # Stopped on the first tick at which the command was older than command_timeout.
    assert ticks * 0.01 == pytest.approx(timeout, abs=0.011)
    assert any("stale" in text for text in harness.logs) or harness.spin_until(
        lambda: any("stale" in text for text in harness.logs)
    )


def test_a_late_tick_of_the_arm_itself_does_not_make_the_command_stale(harness: Harness) -> None:
    """A tick that comes more than command_timeout after the previous one (this process was not scheduled):
    the command fresh at the previous tick still applies; with no command after it, the next tick stops."""
    harness.tick()
    harness.command([0.2, 0.0, 0.0, 0.0, 0.0])
    harness.tick()
    timeout = harness.node.get_parameter("command_timeout").value
    harness.now_ns += round(2 * timeout * 1e9) - round(1e9 / harness.node.config.control_rate)  # late by 2 timeouts
    late = harness.tick()
    assert late.velocity[0] == pytest.approx(0.2)
    assert harness.tick().velocity[0] == 0.0  # no command came during the late period: stale now
    assert harness.spin_until(lambda: any("stale" in t and "previous tick 0.010 s ago" in t for t in harness.logs))


def test_wrong_length_command_is_rejected_with_a_reason(harness: Harness) -> None:
    harness.tick()
    harness.command([0.1, 0.2, 0.3])
    assert harness.node.rejected_commands == 1
    assert harness.spin_until(lambda: any("expected shape (5,), got (3,)" in text for text in harness.logs))
    harness.command([0.1, 0.2, float("nan"), 0.0, 0.0])
    assert harness.node.rejected_commands == 2
    js = harness.tick()
    np.testing.assert_array_equal(js.velocity, np.zeros(5))  # nothing was applied


def test_parameter_changes_are_validated_as_a_whole(harness: Harness) -> None:
    node = harness.node
    bad = node.set_parameters([Parameter("velocity_limits", value=[1.0, 1.0])])[0]
    assert not bad.successful and "expected shape (5,), got (2,)" in bad.reason
    bad = node.set_parameters([Parameter("velocity_limits", value=[1.0, -1.0, 1.0, 1.0, 1.0])])[0]
    assert not bad.successful and ">= 0" in bad.reason
    assert not node.set_parameters([Parameter("command_timeout", value=-1.0)])[0].successful
    assert not node.set_parameters([Parameter("initial_joint_positions", value=[0.0] * 5)])[0].successful  # read-only
    np.testing.assert_array_equal(node.config.velocity_limits, np.ones(5))  # nothing half-applied
    ok = node.set_parameters([Parameter("velocity_limits", value=[0.5] * 5)])[0]
    assert ok.successful
    np.testing.assert_array_equal(node.config.velocity_limits, np.full(5, 0.5))


def test_invalid_start_parameters_raise_a_value_error() -> None:
    with pytest.raises(ValueError, match="inside the joint limits"):
        Harness([Parameter("initial_joint_positions", value=[0.0, 2.0, 0.0, 0.0, 0.0])])
