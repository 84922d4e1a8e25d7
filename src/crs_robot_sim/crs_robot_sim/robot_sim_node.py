"""robot_sim node: the simulated CRS Catalyst-5T arm (a thin adapter over ``integrator`` and ``kinematics``).

Subscribes ``/joint_velocity_controller/commands`` (std_msgs/Float64MultiArray, 5 joint velocities in
rad/s, the ros2_control forward-command convention). Every control period (``control_rate`` Hz) it
integrates the held command over the elapsed time (``integration_substeps`` Euler sub-steps of
:func:`crs_robot_sim.integrator.integrate_joints`, saturated at the velocity limits and clamped into the
joint limits) and publishes

- ``/joint_states`` (sensor_msgs/JointState): positions (rad) and applied velocities (rad/s);
- ``/camera/pose`` (geometry_msgs/PoseStamped): ``T_base_camera = forward_kinematics(q) @ T_tool0_camera``,
  frame_id ``base_link``;
- ``/diagnostics`` every ``diagnostics_period`` s and whenever the command state changes.

A command older than ``command_timeout`` s (by the node clock) is stale and the arm stops (zero velocity),
like MoveIt Servo's ``incoming_command_timeout``; a command of the wrong length or with non-finite values is
rejected with a logged reason (as ros2_control's forward command controller does) and the previous one
keeps its age, so it goes stale.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

import crs_common.ros.conversions as rc
from crs_common.ros import interfaces as itf
from crs_common.ros.diagnostics import DiagnosticsSchedule
from crs_common.ros.node import GraphNode, NodeConfig, ParameterValues, ParamSpec, run_node
from crs_common.validation import FloatArray

from .integrator import JointLimits, euler_step
from .kinematics import JOINT_LIMITS, JOINT_NAMES, N_JOINTS, VELOCITY_LIMITS, forward_kinematics

DEFAULT_INITIAL_Q = (0.24, 0.20, 1.47, -0.16, 0.54)


@dataclass(frozen=True)
class RobotSimConfig(NodeConfig):
    """The robot_sim parameters, validated. Angles rad, velocities rad/s, times s, rates Hz."""

    initial_joint_positions: FloatArray
    control_rate: float
    command_timeout: float
    limits: JointLimits
    T_tool0_camera: FloatArray
    integration_substeps: int
    diagnostics_period: float

    @property
    def velocity_limits(self) -> FloatArray:
        return self.limits.velocity

    @classmethod
    def read(cls, p: ParameterValues) -> RobotSimConfig:
        q0 = p.array("initial_joint_positions", (N_JOINTS,), "rad")
        lo, hi = p.array("joint_limits_min", (N_JOINTS,), "rad"), p.array("joint_limits_max", (N_JOINTS,), "rad")
        limits = JointLimits.checked(np.column_stack([lo, hi]), p["velocity_limits"], p.error)
        if np.any((q0 < lo) | (q0 > hi)):
            raise p.error(
                f"initial_joint_positions: expected values inside the joint limits [{lo.tolist()}, {hi.tolist()}], "
                f"got {q0.tolist()}"
            )
        return cls(
            initial_joint_positions=q0,
            control_rate=p.positive("control_rate"),
            command_timeout=p.positive("command_timeout"),
            limits=limits,
            T_tool0_camera=p.pose("hand_eye"),
            integration_substeps=p.integer("integration_substeps", 1),
            diagnostics_period=p.positive("diagnostics_period"),
        )


PARAMETERS = (
    ParamSpec(
        "initial_joint_positions",
        [float(v) for v in DEFAULT_INITIAL_Q],
        "joint angles at start-up, rad (waist, shoulder, elbow, wrist_pitch, wrist_roll)",
        read_only=True,
    ),
    ParamSpec("control_rate", 100.0, "integration and publishing rate, Hz", 1.0, 10000.0, read_only=True),
    ParamSpec("command_timeout", 0.1, "age after which a command is stale and the arm stops, s", 1e-3, 10.0),
    ParamSpec("joint_limits_min", [float(v) for v in JOINT_LIMITS[:, 0]], "lower joint limits, rad", read_only=True),
    ParamSpec("joint_limits_max", [float(v) for v in JOINT_LIMITS[:, 1]], "upper joint limits, rad", read_only=True),
    ParamSpec("velocity_limits", [float(v) for v in VELOCITY_LIMITS], "per-joint speed limits, rad/s"),
    ParamSpec(
        "hand_eye",
        [0.0] * 6,
        "T_tool0_camera as [x y z (m), phi alpha psi (rad, ZYX Euler)]",
        read_only=True,
    ),
    ParamSpec("integration_substeps", 1, "Euler sub-steps per control period, count", 1, 1000),
    ParamSpec("diagnostics_period", 1.0, "period of the /diagnostics status, s", 1e-3, 3600.0),
)


class RobotSimNode(GraphNode):
    """The simulated arm; see the module docstring for topics and behaviour."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("robot_sim", PARAMETERS, **kwargs)
        self.config: RobotSimConfig = self.watch_parameters(RobotSimConfig.from_parameters, self._apply)
        self.q: FloatArray = self.config.initial_joint_positions.copy()
        self.qdot: FloatArray = np.zeros(N_JOINTS)
        self._command: FloatArray = np.zeros(N_JOINTS)
        self._command_ns: int | None = None  # node-clock time the held command was received
        self._state = "waiting for commands"
        self.rejected_commands = 0
        self._last_tick_ns: int | None = None
        self._diagnostics = DiagnosticsSchedule[str]()
        self._pub_joints = self.topic_publisher(itf.JOINT_STATES)
        self._pub_pose = self.topic_publisher(itf.CAMERA_POSE)
        self._pub_diag = self.topic_publisher(itf.DIAGNOSTICS)
        self.topic_subscription(itf.JOINT_COMMANDS, self._on_command, raw=True)
        self.create_timer(1.0 / self.config.control_rate, self._tick)

    def _apply(self, config: RobotSimConfig) -> None:
        self.config = config

    # -- callbacks --------------------------------------------------------------------------------

    def _on_command(self, data: bytes) -> None:
        try:
            command = rc.command_cdr_values(data, N_JOINTS)
        except rc.ConversionError as exc:
            self.rejected_commands += 1
            self.get_logger().error(f"rejected command on {itf.JOINT_COMMANDS.name}: {exc}", throttle_duration_sec=1.0)
            return
        self._command = command
        self._command_ns = self.now_ns()

    def _tick(self) -> None:
        now = self.now_ns()
        last = self._last_tick_ns
        self._last_tick_ns = now
        command, state = self._active_command(now, last)
        if last is not None and now > last:
            elapsed = (now - last) * 1e-9
            q_before = self.q
            limits, substeps = self.config.limits, self.config.integration_substeps
            dt = elapsed / substeps  # > 0; the command was checked on arrival, q and the limits are the node's own
            for _ in range(substeps):
                self.q = euler_step(self.q, command, dt, limits.position, limits.velocity).q
            self.qdot = (self.q - q_before) / elapsed  # the velocity the arm actually had over the period
        T_base_camera = forward_kinematics(self.q) @ self.config.T_tool0_camera
        self._pub_joints.publish(rc.joint_state_cdr(JOINT_NAMES, self.q, self.qdot, now))
        self._pub_pose.publish(rc.T_to_pose_stamped_cdr(T_base_camera, now, itf.CAMERA_POSE.frame_id))
        if state != self._state:
            if state == "following commands":
                self.get_logger().info(f"{self._state} -> {state}")
            elif self._command_ns is not None:  # the ages tell a silent commander from a late tick of this node
                age, gap = (now - self._command_ns) * 1e-9, (now - (last if last is not None else now)) * 1e-9
                self.get_logger().warn(
                    f"{self._state} -> {state} (last command {age:.3f} s ago, previous tick {gap:.3f} s ago)"
                )
            else:
                self.get_logger().warn(f"{self._state} -> {state}")
        self._publish_diagnostics(now, state)
        self._state = state

    def _active_command(self, now: int, last: int | None) -> tuple[FloatArray, str]:
        """The command to integrate over (last, now] and the state.

        A command is stale when it is older than ``command_timeout``, except when this process itself
        was not scheduled for longer than that (``now - last``: the tick comes late on a loaded machine):
        the commands sent meanwhile wait in its queue, behind this tick (the executor serves timers
        first), so the age says nothing about the commander; the command held at the last tick applies
        if it was fresh then, and the queued commands are taken right after this tick.
        """
        if self._command_ns is None:
            return np.zeros(N_JOINTS), "waiting for commands"
        timeout = self.config.command_timeout
        if (now - self._command_ns) * 1e-9 > timeout:
            stalled = last is not None and (now - last) * 1e-9 > timeout
            if not (stalled and last is not None and (last - self._command_ns) * 1e-9 <= timeout):
                return np.zeros(N_JOINTS), "commands stale, arm stopped"
        return self._command, "following commands"

    def _publish_diagnostics(self, now: int, state: str) -> None:
        if not self._diagnostics.due(now, state, self.config.diagnostics_period):
            return
        level = rc.OK if state == "following commands" else rc.WARN
        values = {
            "q": np.round(self.q, 12).tolist(),
            "qdot": np.round(self.qdot, 12).tolist(),
            "rejected_commands": self.rejected_commands,
        }
        self._pub_diag.publish(
            rc.diagnostic_array_cdr(now, "robot_sim", level, state, values, hardware_id="crs_catalyst_5t_sim")
        )


def main(args: list[str] | None = None) -> int:
    """Console script ``robot_sim_node`` (``--ros-args -p name:=value`` / ``--params-file``)."""
    return run_node(RobotSimNode, args)
