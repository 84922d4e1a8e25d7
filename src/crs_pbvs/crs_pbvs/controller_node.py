"""pbvs_controller node: the PBVS law of :mod:`crs_pbvs.control` as a ROS 2 node (a thin adapter).

Inputs: ``/object_pose`` (estimated ``T_camera_object``, stamped with its image) and ``/joint_states``.
On every joint state it computes one command with :class:`crs_pbvs.control.PBVSController` (eqs.
(24)-(28)) from the newest estimate whose image was taken *before* that joint state (so the choice does
not depend on which message the executor delivers first), and publishes

- ``/joint_velocity_controller/commands`` (std_msgs/Float64MultiArray, 5 joint rates, rad/s): zero when the
  estimate is older than ``estimate_timeout`` s or there is none (status ``no_estimate``);
- ``/pbvs/error`` (geometry_msgs/TwistStamped): ``linear = t_Ed_E`` (m), ``angular = theta*u`` (rad) of
  ``T_Ed_E``, stamped with the estimate's image stamp, frame ``tool0``;
- ``/diagnostics``: the controller status (converged, servoing, decelerating_singularity,
  halted_singularity, at_joint_limit, no_estimate), on every change and every ``diagnostics_period`` s.

Late estimates (the latency fault, or a slow estimator). The law always uses the estimate's stamp, the
image time, never its arrival time: the estimate's age ``joint state stamp - image stamp`` is what
``estimate_timeout`` bounds (and what /diagnostics reports as ``estimate_age_s``); an estimate older than
that is not used (zero command, ``no_estimate``). Under simulated time (``use_sim_time``) an estimate is
taken only by joint states stamped after the clock time at which it arrived, so that a late estimate that
arrives in the same tick as a joint state is used from the next one whatever the callback order (in real
time it has arrived before any later joint state anyway). The law itself does not predict the pose
forward: a latency L acts as a delay in the loop, stable for ``gain * L`` well below ``pi / 2`` (README).

The desired pose ``T_cameradesired_object`` is the parameter ``desired_pose`` ([x y z phi alpha psi], m and
rad, ZYX) and can be captured from the newest estimate with the ``~/capture_desired`` service
(std_srvs/Trigger), as the paper captures the desired image; the capture sets the parameter.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

import crs_common.ros.conversions as rc
from crs_common.ros import interfaces as itf
from crs_common.ros.diagnostics import DiagnosticsSchedule
from crs_common.ros.node import GraphNode, ParamSpec, run_node
from crs_common.se3 import T_to_euler, euler_to_T
from crs_common.validation import FloatArray, as_float_array
from crs_robot_sim.kinematics import JOINT_NAMES, VELOCITY_LIMITS

from .control import ControlError, ControllerConfig, ControlOutput, ControlStatus, PBVSController

#: ``T_cameradesired_object`` of the default scenario (the cube 0.351 m ahead), [x y z phi alpha psi].
DEFAULT_DESIRED_POSE = (0.0011252316, 0.0003696981, 0.3510103463, 2.7658135113, 0.7408601855, -3.1049782228)
_ESTIMATE_BUFFER = 16  # estimates kept to pick the newest one older than a joint state

_DEFAULT = ControllerConfig()


class ControllerNodeConfigError(ControlError):
    """An invalid pbvs_controller parameter value."""


@dataclass(frozen=True)
class ControllerNodeConfig:
    """The node's parameters: the law's :class:`ControllerConfig` plus the goal, hand-eye and timeouts."""

    control: ControllerConfig
    T_cameradesired_object: FloatArray
    T_tool0_camera: FloatArray
    estimate_timeout: float  # s
    diagnostics_period: float  # s

    @classmethod
    def from_parameters(cls, p: dict[str, Any]) -> ControllerNodeConfig:
        err = ControllerNodeConfigError
        desired = as_float_array(p["desired_pose"], (6,), "desired_pose [x y z phi alpha psi] (m, rad)", err)
        hand_eye = as_float_array(p["hand_eye"], (6,), "hand_eye [x y z phi alpha psi] (m, rad)", err)
        vmax = as_float_array(p["velocity_limits"], (len(JOINT_NAMES),), "velocity_limits (rad/s)", err)
        for name in ("estimate_timeout", "diagnostics_period"):
            if not float(p[name]) > 0:
                raise err(f"{name}: expected a value > 0 s, got {p[name]}")
        try:
            control = ControllerConfig(
                gain=float(p["gain"]),
                adaptive_gain=bool(p["adaptive_gain"]),
                gain_at_zero=float(p["gain_at_zero"]),
                gain_at_infinity=float(p["gain_at_infinity"]),
                gain_slope_at_zero=float(p["gain_slope_at_zero"]),
                smooth_start_time=float(p["smooth_start_time"]),
                velocity_limits=tuple(float(v) for v in vmax),
                rotation_weight=float(p["rotation_weight"]),
                convergence_translation=float(p["convergence_translation"]),
                convergence_rotation=float(p["convergence_rotation"]),
                hold_at_convergence=bool(p["hold_at_convergence"]),
            )
        except ControlError as exc:
            raise err(str(exc)) from exc
        return cls(
            control=control,
            T_cameradesired_object=euler_to_T(desired),
            T_tool0_camera=euler_to_T(hand_eye),
            estimate_timeout=float(p["estimate_timeout"]),
            diagnostics_period=float(p["diagnostics_period"]),
        )


PARAMETERS = (
    ParamSpec("gain", _DEFAULT.gain, "lambda of eq. (27), 1/s", 1e-6, 100.0),
    ParamSpec("adaptive_gain", _DEFAULT.adaptive_gain, "use the adaptive gain lambda(||e||) instead of gain, bool"),
    ParamSpec("gain_at_zero", _DEFAULT.gain_at_zero, "adaptive gain lambda(0), 1/s", 1e-6, 100.0),
    ParamSpec("gain_at_infinity", _DEFAULT.gain_at_infinity, "adaptive gain lambda(inf), 1/s", 1e-6, 100.0),
    ParamSpec("gain_slope_at_zero", _DEFAULT.gain_slope_at_zero, "adaptive gain slope at 0, 1/s per unit", 0.0, 1e6),
    ParamSpec("smooth_start_time", _DEFAULT.smooth_start_time, "time constant of the smooth start (0: off), s",
              0.0, 1000.0),
    ParamSpec("velocity_limits", [float(v) for v in VELOCITY_LIMITS], "per-joint rate limits of the command, rad/s"),
    ParamSpec("rotation_weight", _DEFAULT.rotation_weight, "weight of rotation against translation, m/rad",
              1e-6, 1e6),
    ParamSpec("convergence_translation", _DEFAULT.convergence_translation, "converged below this ||t||, m",
              1e-9, 10.0),
    ParamSpec("convergence_rotation", _DEFAULT.convergence_rotation, "converged below this theta, rad", 1e-9, math.pi),
    ParamSpec("hold_at_convergence", _DEFAULT.hold_at_convergence, "command zero while converged, bool"),
    ParamSpec("desired_pose", list(DEFAULT_DESIRED_POSE),
              "T_cameradesired_object as [x y z (m), phi alpha psi (rad, ZYX Euler)]"),
    ParamSpec("hand_eye", [0.0] * 6, "T_tool0_camera as [x y z (m), phi alpha psi (rad, ZYX Euler)]",
              read_only=True),
    ParamSpec("estimate_timeout", 0.25, "age after which an estimate is stale and the command zero, s", 1e-3, 60.0),
    ParamSpec("diagnostics_period", 1.0, "period of the /diagnostics status, s", 1e-3, 3600.0),
)


class PBVSControllerNode(GraphNode):
    """The PBVS controller; see the module docstring for topics and behaviour."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("pbvs_controller", PARAMETERS, **kwargs)
        self.config: ControllerNodeConfig = self.watch_parameters(ControllerNodeConfig.from_parameters, self._apply)
        self.controller = PBVSController(self.config.control, self.config.T_cameradesired_object,
                                         self.config.T_tool0_camera)
        #: (image stamp ns, arrival ns on the node's clock, T_camera_object)
        self._estimates: deque[tuple[int, int, FloatArray]] = deque(maxlen=_ESTIMATE_BUFFER)
        self._estimates_increasing = True  # image stamps strictly increasing along _estimates (the usual stream)
        self._sim_time = bool(self.get_parameter("use_sim_time").value)
        self.last_output: ControlOutput | None = None
        self._diagnostics = DiagnosticsSchedule[ControlStatus]()
        self._last_js_ns: int | None = None
        self._pub_command = self.topic_publisher(itf.JOINT_COMMANDS)
        self._pub_error = self.topic_publisher(itf.PBVS_ERROR)
        self._pub_diag = self.topic_publisher(itf.DIAGNOSTICS)
        self.topic_subscription(itf.OBJECT_POSE, self._on_estimate, raw=True)
        self.topic_subscription(itf.JOINT_STATES, self._on_joint_state, raw=True)
        self.create_service(Trigger, "~/capture_desired", self._on_capture_desired)

    def _apply(self, config: ControllerNodeConfig) -> None:
        desired_changed = not np.array_equal(config.T_cameradesired_object, self.config.T_cameradesired_object)
        self.config = config
        self.controller.config = config.control
        if desired_changed:
            self.controller.set_desired(config.T_cameradesired_object)

    # -- callbacks --------------------------------------------------------------------------------

    def _on_estimate(self, data: bytes) -> None:
        try:
            stamp, T_camera_object = rc.pose_stamped_cdr_to_T(data)
        except rc.ConversionError as exc:
            self.get_logger().error(f"ignored /object_pose: {exc}", throttle_duration_sec=1.0)
            return
        # the arrival time is read only under simulated time (see _estimate_before): a clock read less per estimate
        if self._estimates and stamp <= self._estimates[-1][0]:
            self._estimates_increasing = False  # until the buffer is cleared: the general search
        self._estimates.append((stamp, self.now_ns() if self._sim_time else 0, T_camera_object))

    def _estimate_before(self, stamp_ns: int) -> tuple[int, FloatArray] | None:
        """The newest estimate whose image stamp is strictly before ``stamp_ns`` (and, under simulated time,
        that arrived strictly before it).

        With strictly increasing image stamps (estimates in frame order) the newest one that qualifies is the
        first one from the end; otherwise (a repeated or older stamp) every estimate is compared."""
        if self._estimates_increasing:
            for image_ns, arrival_ns, T in reversed(self._estimates):
                if image_ns < stamp_ns and not (self._sim_time and arrival_ns >= stamp_ns):
                    return image_ns, T
            return None
        best: tuple[int, FloatArray] | None = None
        for image_ns, arrival_ns, T in self._estimates:
            if image_ns < stamp_ns and (best is None or image_ns > best[0]):
                if self._sim_time and arrival_ns >= stamp_ns:
                    continue
                best = (image_ns, T)
        return best

    def _on_joint_state(self, data: bytes) -> None:
        try:
            msg = rc.joint_state_fields(data)
            stamp = msg.stamp_ns
            q = rc.joint_positions(msg, JOINT_NAMES)
        except rc.ConversionError as exc:
            self.get_logger().error(f"ignored /joint_states: {exc}", throttle_duration_sec=1.0)
            return
        if self._last_js_ns is not None and stamp < self._last_js_ns:
            self.get_logger().warn("joint state stamps went back in time: controller reset")
            self.controller.reset(None)
            self._estimates.clear()
            self._estimates_increasing = True
        self._last_js_ns = stamp
        estimate = self._estimate_before(stamp)
        age = math.inf if estimate is None else (stamp - estimate[0]) * 1e-9
        T_camera_object = estimate[1] if estimate is not None and age <= self.config.estimate_timeout else None
        out = self.controller.step(q, T_camera_object, stamp * 1e-9)
        self.last_output = out
        self._pub_command.publish(rc.command_array_cdr(out.joint_velocities))
        if estimate is not None and T_camera_object is not None and all(map(math.isfinite, out.error.tolist())):
            self._pub_error.publish(rc.error_twist_cdr(out.error, estimate[0], itf.PBVS_ERROR.frame_id))
        self._publish_diagnostics(stamp, out, age)

    def _on_capture_desired(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if not self._estimates:
            response.success = False
            response.message = "no estimate on /object_pose yet: nothing to capture"
            return response
        stamp, _, T_camera_object = max(self._estimates, key=lambda item: item[0])
        pose = [float(v) for v in T_to_euler(T_camera_object)]
        result = self.set_parameters([Parameter("desired_pose", Parameter.Type.DOUBLE_ARRAY, pose)])[0]
        response.success = bool(result.successful)
        response.message = (
            f"desired pose captured from the estimate of {stamp * 1e-9:.3f} s: {np.round(pose, 6).tolist()}"
            if result.successful
            else f"capture rejected: {result.reason}"
        )
        return response

    def _publish_diagnostics(self, stamp: int, out: ControlOutput, age: float) -> None:
        previous = self._diagnostics.last_key
        if not self._diagnostics.due(stamp, out.status, self.config.diagnostics_period):
            return
        if previous is not None and previous != out.status:
            self.get_logger().info(f"status {previous.value} -> {out.status.value}")
        level = {
            ControlStatus.CONVERGED: rc.OK,
            ControlStatus.SERVOING: rc.OK,
            ControlStatus.NO_ESTIMATE: rc.WARN,
        }.get(out.status, rc.WARN)
        values = {
            "status": out.status.value,
            "converged": out.converged,
            "translation_error_m": out.translation_error,
            "rotation_error_rad": out.rotation_error,
            "gain": out.gain,
            "condition_number": out.condition_number,
            "estimate_age_s": age,
            "converged_at_s": self.controller.converged_at,
        }
        self._pub_diag.publish(
            rc.diagnostic_array_cdr(stamp, "pbvs_controller", level, out.status.value, values, hardware_id="pbvs")
        )


def main(args: list[str] | None = None) -> int:
    """Console script ``pbvs_controller_node`` (``--ros-args -p name:=value`` / ``--params-file``)."""
    return run_node(PBVSControllerNode, args)
