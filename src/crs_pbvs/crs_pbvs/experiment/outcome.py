"""The outcome of a run, from the messages of the graph as plain arrays (no rclpy).

:class:`RunAccumulator` is fed the ground truth, the estimates and the controller's statuses (by the
graph's monitor, in either run mode) and makes the :class:`RunResult`.
"""

from __future__ import annotations

import itertools
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Self

import numpy as np

from crs_common.metrics import pose_error
from crs_common.validation import FloatArray

from ..control import pbvs_error
from .scenario import Scenario


@dataclass(frozen=True)
class RunResult:
    """The outcome of one run. Errors are of the *true* pose (``/ground_truth/object_pose``) against the goal:
    ``T_Ed_E`` of eq. (24), translation ``||t||`` (m) and rotation ``theta`` (rad).

    ``converged``: the true error is within the scenario's tolerances at the end of the run;
    ``time_to_converge``: the first time (s from the start) after which it stayed within them.
    ``estimate_rms_*``: RMS over frames of the estimate's error against the truth of the same image.
    ``status_time``: seconds spent in each controller status; ``status_changes``: (t s, status).
    """

    converged: bool
    time_to_converge: float | None
    final_translation_error_m: float
    final_rotation_error_rad: float
    estimate_rms_translation_m: float
    estimate_rms_rotation_rad: float
    sim_duration: float
    wall_time: float
    real_time_factor: float
    status_time: dict[str, float]
    status_changes: tuple[tuple[float, str], ...]
    controller_converged_at: float | None
    estimator: str
    frames: int
    estimate_failures: int
    bag_dir: Path | None = None
    message_counts: dict[str, int] = field(default_factory=dict)
    exit_codes: dict[str, int] = field(default_factory=dict)  # multi-process runs: process -> exit code


class RunAccumulator:
    """Collects ground truth, estimates and controller statuses of a run and turns them into a RunResult."""

    def __init__(self, scenario: Scenario, start_ns: int | None = 0) -> None:
        """``start_ns``: the stamp that is t = 0 (None: the first stamp seen, for wall-clock runs)."""
        self.scenario = scenario
        self._T_Cd_O = scenario.T_cameradesired_object
        self._T_E_C = scenario.T_tool0_camera
        self._truth: dict[int, FloatArray] = {}
        self.times: list[float] = []  # s, image stamps of the truth
        self.translation_error: list[float] = []  # m
        self.rotation_error: list[float] = []  # rad
        self.estimate_errors: list[tuple[float, float, float]] = []  # (t s, m, rad)
        self.estimates: list[tuple[float, FloatArray]] = []  # (t s, T_camera_object)
        self.status_changes: list[tuple[float, str]] = []
        self.controller_converged_at: float | None = None
        self.estimate_failures = 0
        self._start_ns = start_ns

    def _t(self, stamp_ns: int) -> float:
        if self._start_ns is None:
            self._start_ns = stamp_ns
        return (stamp_ns - self._start_ns) * 1e-9

    def add_truth(self, stamp_ns: int, T_camera_object: FloatArray) -> None:
        self._truth[stamp_ns] = T_camera_object
        e = pbvs_error(T_camera_object, self._T_Cd_O, self._T_E_C)
        self.times.append(self._t(stamp_ns))
        self.translation_error.append(float(np.linalg.norm(e[:3])))
        self.rotation_error.append(float(np.linalg.norm(e[3:])))

    def add_estimate(self, stamp_ns: int, T_camera_object: FloatArray) -> None:
        self.estimates.append((self._t(stamp_ns), T_camera_object))
        truth = self._truth.get(stamp_ns)
        if truth is None:
            return
        dt, dr = pose_error(T_camera_object, truth)
        self.estimate_errors.append((self._t(stamp_ns), dt, dr))

    @property
    def status(self) -> str:
        """The controller's latest status ("starting" before the first)."""
        return self.status_changes[-1][1] if self.status_changes else "starting"

    def latest_errors(self) -> tuple[float, float]:
        """The latest (translation m, rotation rad) PBVS error of the truth (NaN before the first)."""
        if not self.times:
            return math.nan, math.nan
        return self.translation_error[-1], self.rotation_error[-1]

    def add_status(self, stamp_ns: int, status: str, values: dict[str, str]) -> None:
        if not self.status_changes or self.status_changes[-1][1] != status:
            self.status_changes.append((self._t(stamp_ns), status))
        conv = values.get("converged_at_s", "None")  # the controller's clock, s
        self.controller_converged_at = None if conv == "None" else self._t(round(float(conv) * 1e9))

    def result(self, sim_duration: float, wall_time: float, **extra: Any) -> RunResult:
        s = self.scenario
        tr = np.asarray(self.translation_error)
        rot = np.asarray(self.rotation_error)
        inside = (tr <= s.convergence_translation) & (rot <= s.convergence_rotation)
        converged = bool(inside.size and inside[-1])
        time_to_converge = None
        if converged:
            outside = np.flatnonzero(~inside)
            first = 0 if outside.size == 0 else int(outside[-1]) + 1
            time_to_converge = self.times[first]
        est = np.asarray([(a, b) for _, a, b in self.estimate_errors]).reshape(-1, 2)
        status_time: dict[str, float] = {}
        for (t0, status), (t1, _) in itertools.pairwise([*self.status_changes, (sim_duration, "")]):
            status_time[status] = status_time.get(status, 0.0) + max(0.0, t1 - t0)
        return RunResult(
            converged=converged,
            time_to_converge=time_to_converge,
            final_translation_error_m=float(tr[-1]) if tr.size else math.nan,
            final_rotation_error_rad=float(rot[-1]) if rot.size else math.nan,
            estimate_rms_translation_m=float(np.sqrt(np.mean(est[:, 0] ** 2))) if len(est) else math.nan,
            estimate_rms_rotation_rad=float(np.sqrt(np.mean(est[:, 1] ** 2))) if len(est) else math.nan,
            sim_duration=sim_duration,
            wall_time=wall_time,
            real_time_factor=sim_duration / wall_time if wall_time > 0 else math.inf,
            status_time=status_time,
            status_changes=tuple(self.status_changes),
            controller_converged_at=self.controller_converged_at,
            estimator=s.estimator,
            frames=len(self.times),
            estimate_failures=self.estimate_failures,
            **extra,
        )


class GraphRun(ABC):
    """What both run modes' graphs share: a context manager that closes the graph on exit."""

    @abstractmethod
    def close(self) -> None:
        """Release everything the graph holds (idempotent)."""

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
