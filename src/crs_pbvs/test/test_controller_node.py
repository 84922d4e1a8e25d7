"""pbvs_controller node in an isolated Context: command = the core law for the same inputs, the estimate rule
(newest one taken before the joint state, stale -> zero), /pbvs/error, ~/capture_desired, parameters."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from crs_common.ros import conversions as rc
from crs_common.ros.testing import NodeHarness
from crs_common.se3 import T_to_euler, euler_to_T, make_T
from crs_pbvs.control import ControllerConfig, PBVSController, pbvs_error
from crs_pbvs.controller_node import DEFAULT_DESIRED_POSE, PBVSControllerNode
from crs_robot_sim.kinematics import JOINT_NAMES

pytestmark = pytest.mark.ros
Q = np.array([0.24, 0.20, 1.47, -0.16, 0.54])
T_EST = make_T(np.eye(3), [0.05, -0.02, 0.45]) @ euler_to_T([0, 0, 0, 0.2, -0.1, 0.3])


class Harness(NodeHarness[PBVSControllerNode]):
    def __init__(self) -> None:
        super().__init__(lambda context: PBVSControllerNode(context=context))
        self.commands: list[Float64MultiArray] = []
        self.errors: list[TwistStamped] = []
        self.probe.create_subscription(Float64MultiArray, "/joint_velocity_controller/commands",
                                       self.commands.append, 10)
        self.probe.create_subscription(TwistStamped, "/pbvs/error", self.errors.append, 10)
        self.estimates = self.probe.create_publisher(PoseStamped, "/object_pose", 10)
        self.joints = self.probe.create_publisher(JointState, "/joint_states", 10)
        self.capture = self.probe.create_client(Trigger, "/pbvs_controller/capture_desired")
        assert self.spin_until(lambda: self.joints.get_subscription_count() == 1 and self.capture.service_is_ready())

    def estimate(self, T_camera_object: np.ndarray, stamp_ns: int) -> None:
        n = self.node.received["/object_pose"]
        self.estimates.publish(rc.T_to_pose_stamped(T_camera_object, stamp_ns, "camera_optical_frame"))
        assert self.spin_until(lambda: self.node.received["/object_pose"] > n)

    def joint_state(self, q: np.ndarray, stamp_ns: int) -> np.ndarray:
        n = len(self.commands)
        self.joints.publish(rc.joint_state(JOINT_NAMES, q, np.zeros(5), stamp_ns))
        published = self.node.published
        assert self.spin_until(lambda: len(self.commands) > n and len(self.errors) == published["/pbvs/error"])
        return np.asarray(self.commands[-1].data)

    def call_capture(self) -> Trigger.Response:
        future = self.capture.call_async(Trigger.Request())
        assert self.spin_until(future.done)
        return future.result()


@pytest.fixture
def harness() -> Iterator[Harness]:
    h = Harness()
    yield h
    h.close()


def test_command_is_the_core_law_with_the_estimate_taken_before_the_joint_state(harness: Harness) -> None:
    harness.estimate(T_EST, 1_000_000_000)
    # Same stamp as the image: the estimate is not "before" this joint state -> no estimate, zero command.
    np.testing.assert_array_equal(harness.joint_state(Q, 1_000_000_000), np.zeros(5))
    assert harness.node.last_output.status.value == "no_estimate"
    cmd = harness.joint_state(Q, 1_010_000_000)
    core = PBVSController(ControllerConfig(), euler_to_T(DEFAULT_DESIRED_POSE), np.eye(4))
    core.step(Q, None, 1.0)
    T_sent = rc.pose_stamped_to_T(rc.T_to_pose_stamped(T_EST, 0, ""))  # what the node received, bit for bit
    expected = core.step(Q, T_sent, 1.01)
    np.testing.assert_array_equal(cmd, expected.joint_velocities)
    assert np.linalg.norm(cmd) > 0
    err = harness.errors[-1]
    assert rc.stamp_to_ns(err.header.stamp) == 1_000_000_000  # the image stamp
    np.testing.assert_allclose(rc.twist_to_error(err), pbvs_error(T_EST, euler_to_T(DEFAULT_DESIRED_POSE), np.eye(4)))


def test_stale_estimate_gives_zero_velocity(harness: Harness) -> None:
    harness.estimate(T_EST, 1_000_000_000)
    assert np.linalg.norm(harness.joint_state(Q, 1_200_000_000)) > 0  # 0.2 s old: still fresh (timeout 0.25 s)
    np.testing.assert_array_equal(harness.joint_state(Q, 1_260_000_000), np.zeros(5))
    assert harness.node.last_output.status.value == "no_estimate"


def test_capture_desired_takes_the_newest_estimate(harness: Harness) -> None:
    response = harness.call_capture()
    assert not response.success and "no estimate" in response.message
    harness.estimate(T_EST, 2_000_000_000)
    response = harness.call_capture()
    assert response.success, response.message
    np.testing.assert_allclose(harness.node.get_parameter("desired_pose").value, T_to_euler(T_EST), atol=1e-12)
    # At the captured goal the error is zero: converged, zero command.
    np.testing.assert_array_equal(harness.joint_state(Q, 2_010_000_000), np.zeros(5))
    assert harness.node.last_output.status.value == "converged"
    np.testing.assert_allclose(rc.twist_to_error(harness.errors[-1]), np.zeros(6), atol=1e-9)


def test_parameters_are_validated(harness: Harness) -> None:
    node = harness.node
    assert not node.set_parameters([Parameter("gain", value=-1.0)])[0].successful
    bad = node.set_parameters([Parameter("desired_pose", value=[0.0, 0.0, 0.3])])[0]
    assert not bad.successful and "expected shape (6,), got (3,)" in bad.reason
    assert not node.set_parameters([Parameter("hand_eye", value=[0.0] * 6)])[0].successful  # read-only
    assert node.set_parameters([Parameter("gain", value=1.5)])[0].successful
    assert node.controller.config.gain == 1.5


@pytest.mark.parametrize("sim_time", [False, True])
def test_estimate_rule_is_the_newest_qualifying_estimate_in_any_arrival_order(
    harness: Harness, sim_time: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The node's pick (a search from the end while the image stamps increase, else a full one) against a brute
    # force over everything received: in-order streams, then a repeated and an older stamp, under both clocks.
    node = harness.node
    node._sim_time = sim_time
    arrival = iter(range(1_005_000_000, 10**10, 11_000_000))  # lagging more and more behind the image stamps
    monkeypatch.setattr(node, "now_ns", lambda: next(arrival))
    rng = np.random.default_rng(4)
    stamps = [1_000_000_000 + 10_000_000 * k for k in range(12)]
    stamps += [stamps[-1], stamps[5], *(stamps[-1] + 10_000_000 * k for k in range(1, 8))]  # repeat, older, on
    received: list[tuple[int, int, float]] = []  # (image stamp, arrival, translation x as the estimate's tag)
    for i, stamp in enumerate(stamps):
        x = float(i)
        node._on_estimate(serialize_message(rc.T_to_pose_stamped(make_T(np.eye(3), [x, 0.0, 0.5]), stamp, "c")))
        received.append((stamp, node._estimates[-1][1], x))
        kept = received[-len(node._estimates):]
        for query in (stamp, stamp + 1, stamp + int(rng.integers(-30_000_000, 30_000_000)), 0, 10**10):
            best = None
            for image_ns, arrival_ns, tag in kept:  # the rule, written out
                if image_ns < query and not (sim_time and arrival_ns >= query):
                    if best is None or image_ns > best[0]:
                        best = (image_ns, tag)
            got = node._estimate_before(query)
            assert (None if got is None else (got[0], float(got[1][0, 3]))) == best, (i, query)
    assert not node._estimates_increasing  # the full search was exercised too
