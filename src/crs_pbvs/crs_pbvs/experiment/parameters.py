"""A scenario's node parameters, for both run modes: overrides, the parameters per node, the params file.

The in-process graph passes :func:`scenario_parameters` as ``parameter_overrides``; the multi-process graph
and ``crs-pbvs params`` write them as a ROS 2 ``--params-file`` (:func:`params_file_text`).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any, TypedDict, Unpack

import yaml

from crs_common.se3 import T_to_euler
from crs_vision_sim.faults import FAULT_RANGES

from .scenario import Scenario


def _floats(values: Iterable[float]) -> list[float]:
    return [float(v) for v in values]


class ScenarioOverrides(TypedDict, total=False):
    """A run's overrides of its scenario's fields (``None`` or absent: keep the scenario's value)."""

    estimator: str | None
    pixel_noise: float | None
    seed: int | None


def scenario_with_overrides(scenario: Scenario, **overrides: Unpack[ScenarioOverrides]) -> Scenario:
    """``scenario`` with a run's overrides (``None``: keep the scenario's value), validated by
    :meth:`Scenario.replace`; the same object when nothing is overridden."""
    unknown = sorted(set(overrides) - set(ScenarioOverrides.__annotations__))
    if unknown:
        raise TypeError(f"scenario_with_overrides: unexpected keyword argument(s) {', '.join(unknown)}")
    changes = {k: v for k, v in overrides.items() if v is not None}
    return scenario.replace(**changes) if changes else scenario


def scenario_parameters(scenario: Scenario) -> dict[str, dict[str, Any]]:
    """The node parameters of a scenario, ``{node name: {parameter: value}}``, for both run modes.

    The in-process graph passes them as ``parameter_overrides``; the multi-process graph writes them to a
    ``--params-file``. The scenario's faults go to vision_sim (image faults, latency, calibration errors of
    the published camera_info) and, as ``hand_eye + hand_eye_error``, to the controller's ``hand_eye``
    (robot_sim carries the true one). The controller's goal is the scenario's ``T_cameradesired_object`` (the view from
    the desired joints) as ``desired_pose`` [x y z phi alpha psi].
    """
    return {
        "robot_sim": {
            "initial_joint_positions": _floats(scenario.initial_joint_positions),
            "control_rate": float(scenario.control_rate),
            "hand_eye": _floats(scenario.hand_eye),
        },
        "vision_sim": {
            "camera_rate": float(scenario.camera_rate),
            "projection_model": scenario.projection_model,
            "pixel_noise": float(scenario.pixel_noise),
            "seed": int(scenario.seed),
            "object_pose": _floats(scenario.object_pose),
            "image_desired_pose": _floats(T_to_euler(scenario.T_cameradesired_object)),
            # the camera's faults (crs_vision_sim.faults); the hand-eye error goes to the controller below
            **{name: float(getattr(scenario.faults, name)) for name in FAULT_RANGES},
        },
        "pose_estimator": {"estimator": scenario.estimator},
        "pbvs_controller": {
            "gain": float(scenario.gain),
            "desired_pose": _floats(T_to_euler(scenario.T_cameradesired_object)),
            "hand_eye": _floats(scenario.configured_hand_eye),  # what the controller is told (hand_eye_error)
            "convergence_translation": float(scenario.convergence_translation),
            "convergence_rotation": float(scenario.convergence_rotation),
        },
        "scene": {
            "object_pose": _floats(scenario.object_pose),
            "desired_pose": _floats(T_to_euler(scenario.T_cameradesired_object)),
            "hand_eye": _floats(scenario.hand_eye),
        },
    }


def recorder_tf_parameters(scenario: Scenario) -> dict[str, Any]:
    """The bag recorder's parameters that make it write /tf from /joint_states for ``scenario``, one per frame."""
    # One /tf per camera frame (30 Hz by default), not per joint state: a tree for every image is what a
    # viewer needs, and each one costs a forward kinematics and a scipy quaternion in the recorder.
    return {"tf": True, "tf_hand_eye": _floats(scenario.hand_eye), "tf_object_pose": _floats(scenario.object_pose),
            "tf_period": 1.0 / float(scenario.camera_rate)}


def params_file_text(params: dict[str, dict[str, Any]]) -> str:
    """A ROS 2 parameters file (YAML): ``<node>: {ros__parameters: {...}}`` for each node."""
    document = {node: {"ros__parameters": values} for node, values in params.items()}
    return yaml.safe_dump(document, sort_keys=False, default_flow_style=None)


def write_params_file(params: dict[str, dict[str, Any]], path: str | Path) -> Path:
    """Write :func:`params_file_text` of ``params`` to ``path``; returns the path."""
    out = Path(path)
    out.write_text(params_file_text(params), encoding="utf-8")
    return out
