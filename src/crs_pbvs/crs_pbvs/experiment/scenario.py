"""Scenario files (DESIGN.md section 9): one YAML format for the runner, the tests and outside tests.

Angles in radians, lengths in metres, times in seconds. Every field has a default, so an empty file is the
default scenario (the paper's servo experiment); an unknown field, a value of the wrong type or length, a
configuration outside the joint limits or one from which the cube is not fully in view is a
:class:`ScenarioError` that names the field and says what was expected and what was received.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

import crs_robot_sim.kinematics as kinematics
from crs_common.se3 import euler_to_T, inverse
from crs_common.validation import CrsValueError, FloatArray
from crs_vision_sim.camera import PROJECTION_MODELS, PinholeCamera
from crs_vision_sim.faults import NO_FAULTS, FaultError, Faults, configured_hand_eye
from crs_vision_sim.object_model import CUBE_POINTS, transform_points

DEFAULT_SCENARIO_PATH = Path(__file__).with_name("scenarios") / "default.yaml"

#: The largest Jacobian condition number a scenario may start or end at (q = 0 is singular).
MAX_START_CONDITION_NUMBER = 100.0


class ScenarioError(CrsValueError):
    """An invalid scenario file or field."""


def _vector(n: int) -> Any:
    return field(metadata={"length": n})


@dataclass(frozen=True)
class Scenario:
    """One servo experiment. Field defaults are the paper's experiment (``scenarios/default.yaml``)."""

    initial_joint_positions: tuple[float, ...] = _vector(5)  # rad, where the arm starts
    desired_joint_positions: tuple[float, ...] = _vector(5)  # rad, where the desired image is taken
    object_pose: tuple[float, ...] = _vector(6)  # T_base_object: x y z (m), ZYX Euler angles (rad)
    hand_eye: tuple[float, ...] = _vector(6)  # T_tool0_camera, same form
    estimator: str = "posit"  # posit | posit_refined | epnp | ekf | posit_ransac
    pixel_noise: float = 0.0  # px, standard deviation of the feature noise
    camera_rate: float = 30.0  # Hz
    control_rate: float = 100.0  # Hz
    gain: float = 0.5  # lambda, 1/s
    duration: float = 20.0  # s of simulated time
    seed: int = 0
    projection_model: str = "perspective"  # perspective | scaled_orthographic (eq. (2) or (3))
    convergence_translation: float = 0.0005  # m
    convergence_rotation: float = math.radians(0.5)  # rad
    #: faults of a real camera (crs_vision_sim.faults), all off by default
    faults: Faults = NO_FAULTS

    # -- derived transforms -------------------------------------------------------------------

    @property
    def T_base_object(self) -> FloatArray:
        return euler_to_T(self.object_pose)

    @property
    def T_tool0_camera(self) -> FloatArray:
        """The true hand-eye transform (what the arm carries)."""
        return euler_to_T(self.hand_eye)

    @property
    def configured_hand_eye(self) -> tuple[float, ...]:
        """The hand-eye pose vector the controller is told about: ``hand_eye + faults.hand_eye_error``."""
        return configured_hand_eye(self.hand_eye, self.faults)

    @property
    def T_tool0_camera_configured(self) -> FloatArray:
        return euler_to_T(self.configured_hand_eye)

    def T_camera_object_at(self, q: Any) -> FloatArray:
        """True ``T_camera_object`` with the arm at joint angles q."""
        T_base_camera = kinematics.forward_kinematics(q) @ self.T_tool0_camera
        return inverse(T_base_camera) @ self.T_base_object

    @property
    def T_cameradesired_object(self) -> FloatArray:
        """The desired ``T_camera_object``: the pose seen in the desired image (at the desired joints)."""
        return self.T_camera_object_at(self.desired_joint_positions)

    # -- conversion ---------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """Plain YAML-ready values (lists, floats, ints, strings)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, Faults):
                out[f.name] = value.to_dict()
            else:
                out[f.name] = [float(v) for v in value] if isinstance(value, tuple) else value
        return out

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    def replace(self, **changes: Any) -> Scenario:
        """A copy with some fields changed, validated like a file."""
        return scenario_from_dict({**self.to_dict(), **changes})


def _defaults() -> dict[str, Any]:
    return copy.deepcopy(_default_fields())


@functools.cache
def _default_fields() -> dict[str, Any]:
    """The default scenario file, parsed once (sweeps validate thousands of scenarios)."""
    with DEFAULT_SCENARIO_PATH.open(encoding="utf-8") as fh:
        data = yaml.safe_load(fh)
    return dict(data)


def read_yaml_file(path: Path, what: str, error: type[CrsValueError]) -> Any:
    """The parsed YAML of ``path`` (a ``what`` file); an unreadable file or bad YAML raises ``error``."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise error(f"{path}: cannot read the {what} file ({exc.strerror or exc})") from exc
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise error(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from exc


def load_scenario(path: str | Path | None = None) -> Scenario:
    """Read a scenario YAML file (``None``: the default scenario); raises :class:`ScenarioError`."""
    if path is None:
        return scenario_from_dict({})
    p = Path(path)
    data = read_yaml_file(p, "scenario", ScenarioError)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ScenarioError(f"{p}: expected a mapping of scenario fields, got {type(data).__name__}")
    try:
        return scenario_from_dict(data)
    except ScenarioError as exc:
        raise ScenarioError(f"{p}: {exc}") from exc


def scenario_from_dict(data: dict[str, Any]) -> Scenario:
    """Validate a mapping of fields (missing fields take the default scenario's values)."""
    fields = {f.name: f for f in dataclasses.fields(Scenario)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ScenarioError(f"unknown field(s) {', '.join(unknown)}; valid fields: {', '.join(fields)}")
    merged = {**_defaults(), **data}
    values: dict[str, Any] = {}
    for name, f in fields.items():
        if name not in merged:
            default = f.default
            if default is dataclasses.MISSING:
                raise ScenarioError(f"{name}: missing from the default scenario file {DEFAULT_SCENARIO_PATH}")
            values[name] = default
            continue
        values[name] = _coerce(name, merged[name], f)
    scenario = Scenario(**values)
    _check(scenario)
    return scenario


def _coerce(name: str, value: Any, f: dataclasses.Field[Any]) -> Any:
    if name == "faults":
        if isinstance(value, Faults):
            return value
        try:
            return Faults.from_dict(value)
        except (FaultError, TypeError) as exc:
            raise ScenarioError(str(exc)) from exc
    length = f.metadata.get("length")
    if length is not None:
        if not isinstance(value, list | tuple) or len(value) != length:
            raise ScenarioError(f"{name}: expected a list of {length} numbers, got {value!r}")
        return tuple(_number(f"{name}[{i}]", v) for i, v in enumerate(value))
    if f.type == "str" or isinstance(f.default, str):
        if not isinstance(value, str):
            raise ScenarioError(f"{name}: expected a string, got {value!r}")
        return value
    if isinstance(f.default, bool) or f.type == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{name}: expected an integer, got {value!r}")
        return value
    return _number(name, value)


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ScenarioError(f"{name}: expected a finite number, got {value!r}")
    return float(value)


def _check(s: Scenario) -> None:
    from crs_pose_estimation import ESTIMATOR_NAMES  # the estimator package owns the list of names

    if s.estimator not in ESTIMATOR_NAMES:
        raise ScenarioError(f"estimator: expected one of {', '.join(ESTIMATOR_NAMES)}, got {s.estimator!r}")
    if s.projection_model not in PROJECTION_MODELS:
        raise ScenarioError(
            f"projection_model: expected one of {', '.join(PROJECTION_MODELS)}, got {s.projection_model!r}"
        )
    positive = {
        "camera_rate": s.camera_rate,
        "control_rate": s.control_rate,
        "gain": s.gain,
        "duration": s.duration,
        "convergence_translation": s.convergence_translation,
        "convergence_rotation": s.convergence_rotation,
    }
    for name, value in positive.items():
        if not value > 0:
            raise ScenarioError(f"{name}: expected a value > 0, got {value}")
    if s.pixel_noise < 0:
        raise ScenarioError(f"pixel_noise: expected a standard deviation >= 0 px, got {s.pixel_noise}")
    if s.seed < 0:
        raise ScenarioError(f"seed: expected an integer >= 0, got {s.seed}")
    camera = PinholeCamera()
    for name in ("initial_joint_positions", "desired_joint_positions"):
        q = np.asarray(getattr(s, name))
        try:
            kinematics.check_limits(q)
        except kinematics.JointLimitError as exc:
            raise ScenarioError(f"{name}: {exc}") from exc
        cond = kinematics.condition_number(q)
        if not cond < MAX_START_CONDITION_NUMBER:
            raise ScenarioError(
                f"{name}: expected a configuration away from singularities (Jacobian condition number < "
                f"{MAX_START_CONDITION_NUMBER:g}), got {cond:.3g}"
            )
        P_c = transform_points(s.T_camera_object_at(q), CUBE_POINTS)
        seen = camera.visible(P_c)
        if not seen.all():
            raise ScenarioError(
                f"{name}: expected the whole cube in view of the camera, but object point(s) "
                f"{np.flatnonzero(~seen).tolist()} are not visible from this configuration"
            )
