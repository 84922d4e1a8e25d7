"""Figures of a servo run: the paper's Figures 5-16 and the views a robotics engineer checks first.

Input is a :class:`RunData` (arrays extracted from a bag by :mod:`crs_pbvs.experiment.rundata`, or filled by
any other source); output is PNG files. Matplotlib runs on the non-interactive Agg backend.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes

from crs_common.se3 import T_to_euler
from crs_common.validation import FloatArray
from crs_robot_sim.kinematics import JOINT_LIMITS, JOINT_NAMES, condition_number

from .reestimate import EstimatorErrors

POSE_LABELS = ("x (mm)", "y (mm)", "z (mm)", "roll phi (deg)", "pitch alpha (deg)", "yaw psi (deg)")
ERROR_LABELS = ("t_x (mm)", "t_y (mm)", "t_z (mm)", "theta u_x (deg)", "theta u_y (deg)", "theta u_z (deg)")
_SCALE = np.array([1000.0, 1000.0, 1000.0, 180 / np.pi, 180 / np.pi, 180 / np.pi])


def _label_time_axes(a: Axes, ylabel: str, title: str, ncol: int = 1) -> None:
    """Label a plot against time (s), with a grid and a small legend."""
    a.set_xlabel("time (s)")
    a.set_ylabel(ylabel)
    a.set_title(title)
    a.grid(True, alpha=0.3)
    a.legend(loc="best", fontsize="x-small", ncol=ncol)


def save_figure(fig: plt.Figure, path: str | os.PathLike[str], dpi: int) -> Path:
    """Lay ``fig`` out, write it to ``path`` (creating its folder), close it; returns the path."""
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out


def _empty() -> FloatArray:
    return np.zeros((0,))


@dataclass
class RunData:
    """Time series of one run; times in seconds from the start of the run, poses ``T_camera_object``."""

    t_error: FloatArray = field(default_factory=_empty)  # (K,)
    error: FloatArray = field(default_factory=lambda: np.zeros((0, 6)))  # (K, 6) [t; theta*u] of T_Ed_E
    t_true: FloatArray = field(default_factory=_empty)
    T_true: FloatArray = field(default_factory=lambda: np.zeros((0, 4, 4)))  # ground truth
    t_estimate: FloatArray = field(default_factory=_empty)
    T_estimate: FloatArray = field(default_factory=lambda: np.zeros((0, 4, 4)))  # /object_pose
    estimator_label: str = "estimate"
    t_features: FloatArray = field(default_factory=_empty)
    features: FloatArray = field(default_factory=lambda: np.zeros((0, 8, 2)))  # (F, N, 2) px, NaN hidden
    image_size: tuple[int, int] = (1280, 1024)
    t_joints: FloatArray = field(default_factory=_empty)
    q: FloatArray = field(default_factory=lambda: np.zeros((0, 5)))
    qdot: FloatArray = field(default_factory=lambda: np.zeros((0, 5)))
    T_desired: FloatArray | None = None  # T_cameradesired_object, when known
    title: str = "PBVS run"


def _poses(T: FloatArray, unwrap: bool = True) -> FloatArray:
    """Pose components in mm and deg; the Euler angles unwrapped along the series (phi sits near +-180 deg
    in the default view, and a wrap would draw a false jump of 360 deg)."""
    w = np.array([T_to_euler(Ti) for Ti in T]).reshape(-1, 6)
    if unwrap and len(w):
        w[:, 3:] = np.unwrap(w[:, 3:], axis=0)
    return w * _SCALE


def _no_data(ax: Axes, what: str) -> None:
    ax.text(0.5, 0.5, f"no {what} in this run", ha="center", va="center", transform=ax.transAxes)


def plot_pose_components(ax: Sequence[Axes], data: RunData) -> None:
    """Figures 11-16: each relative-pose component, desired vs current (true), over time."""
    current = _poses(data.T_true) if len(data.T_true) else None
    desired = _poses(data.T_desired[None])[0] if data.T_desired is not None else None
    if current is not None and desired is not None:
        # put the desired angles on the same branch as the end of the unwrapped current series
        turns = np.round((current[-1, 3:] - desired[3:]) / 360.0)
        desired[3:] += 360.0 * turns
    for i, a in enumerate(ax):
        if current is not None:
            a.plot(data.t_true, current[:, i], label="current (true)")
        else:
            _no_data(a, "ground truth")
        if desired is not None:
            a.axhline(desired[i], color="k", linestyle="--", label="desired")
        a.set_xlabel("time (s)")
        a.set_ylabel(POSE_LABELS[i])
        a.grid(True, alpha=0.3)
    ax[0].legend(loc="best", fontsize="small")


def plot_estimates(ax: Sequence[Axes], data: RunData) -> None:
    """Figures 5-10: each pose component, estimated vs true."""
    true = _poses(data.T_true) if len(data.T_true) else None
    est = _poses(data.T_estimate) if len(data.T_estimate) else None
    if true is not None and est is not None:
        # the estimate on the same angle branch as the truth at its first sample
        turns = np.round((est[0, 3:] - true[0, 3:]) / 360.0)
        est[:, 3:] -= 360.0 * turns
    for i, a in enumerate(ax):
        if true is not None:
            a.plot(data.t_true, true[:, i], label="true", linewidth=2.0)
        if est is not None:
            a.plot(data.t_estimate, est[:, i], label=data.estimator_label, linestyle="--")
        if true is None and est is None:
            _no_data(a, "poses")
        a.set_xlabel("time (s)")
        a.set_ylabel(POSE_LABELS[i])
        a.grid(True, alpha=0.3)
    ax[0].legend(loc="best", fontsize="small")


def plot_error(a: Axes, data: RunData) -> None:
    """The six components of the PBVS error [t; theta*u] of T_Ed_E (mm and deg) on one axis."""
    if not len(data.error):
        _no_data(a, "PBVS error")
        return
    scaled = data.error * _SCALE
    for i in range(6):
        a.plot(data.t_error, scaled[:, i], label=ERROR_LABELS[i])
    a.axhline(0.0, color="k", linewidth=0.8)
    _label_time_axes(a, "error (mm, deg)", "PBVS error of T_Ed_E", ncol=2)


def plot_features(a: Axes, data: RunData) -> None:
    """Image-plane trajectories of the features, start (o) and end (x), inside the image frame."""
    w, h = data.image_size
    a.add_patch(plt.Rectangle((0, 0), w, h, fill=False, color="k"))
    if not len(data.features):
        _no_data(a, "features")
    for j in range(data.features.shape[1] if data.features.ndim == 3 else 0):
        track = data.features[:, j]
        line = a.plot(track[:, 0], track[:, 1], linewidth=1.0, label=f"point {j}")[0]
        ok = np.flatnonzero(~np.isnan(track).any(axis=1))
        if ok.size:
            a.plot(*track[ok[0]], "o", color=line.get_color())
            a.plot(*track[ok[-1]], "x", color=line.get_color())
    a.set_xlim(-20, w + 20)
    a.set_ylim(h + 20, -20)  # image v grows downwards
    a.set_aspect("equal")
    a.set_xlabel("u (px)")
    a.set_ylabel("v (px)")
    a.set_title("feature trajectories (o start, x end)")


def plot_joints(a: Axes, data: RunData) -> None:
    """Joint positions (deg) with their limits as dotted lines of the same colour."""
    if not len(data.q):
        _no_data(a, "joint states")
        return
    for i, name in enumerate(JOINT_NAMES):
        line = a.plot(data.t_joints, np.degrees(data.q[:, i]), label=name)[0]
        for limit in np.degrees(JOINT_LIMITS[i]):
            if abs(limit) < 180:
                a.axhline(limit, color=line.get_color(), linestyle=":", linewidth=0.8)
    _label_time_axes(a, "joint position (deg)", "joints (dotted: limits)")


def plot_joint_velocities(a: Axes, data: RunData) -> None:
    if not len(data.qdot):
        _no_data(a, "joint velocities")
        return
    for i, name in enumerate(JOINT_NAMES):
        a.plot(data.t_joints, data.qdot[:, i], label=name)
    _label_time_axes(a, "joint velocity (rad/s)", "joint velocities")


def plot_condition(a: Axes, data: RunData) -> None:
    """The Jacobian's condition number along the run, computed from the recorded joint positions."""
    if not len(data.q):
        _no_data(a, "joint states")
        return
    cond = np.array([condition_number(qi) for qi in data.q])
    a.plot(data.t_joints, cond)
    finite = cond[np.isfinite(cond)]
    if finite.size and finite.max() > 10 * finite.min():
        a.set_yscale("log")  # a wide range (near a singularity) reads better on a log axis
    a.set_xlabel("time (s)")
    a.set_ylabel("condition number of J (-)")
    a.set_title("Jacobian condition number")
    a.grid(True, alpha=0.3, which="both")


def make_figures(data: RunData, out_dir: str | Path) -> list[Path]:
    """Write every figure of the run into ``out_dir``; returns the paths, the overview last."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []

    def save(fig: plt.Figure, name: str) -> None:
        written.append(save_figure(fig, out / name, dpi=100))

    fig, axes = plt.subplots(2, 3, figsize=(14, 7))
    plot_pose_components(axes.ravel(), data)
    fig.suptitle(f"{data.title}: relative pose, desired vs current (paper Figs. 11-16)")
    save(fig, "pose_vs_desired.png")

    fig, axes = plt.subplots(2, 3, figsize=(14, 7))
    plot_estimates(axes.ravel(), data)
    fig.suptitle(f"{data.title}: estimated vs true pose (paper Figs. 5-10)")
    save(fig, "estimate_vs_true.png")

    for name, fn in (
        ("error.png", plot_error),
        ("features.png", plot_features),
        ("joints.png", plot_joints),
        ("joint_velocities.png", plot_joint_velocities),
        ("condition_number.png", plot_condition),
    ):
        fig, a = plt.subplots(figsize=(8, 5))
        fn(a, data)
        save(fig, name)

    fig, axes = plt.subplots(2, 3, figsize=(16, 9))
    plot_error(axes[0, 0], data)
    plot_features(axes[0, 1], data)
    plot_estimates([axes[0, 2]], data)
    axes[0, 2].set_title("x: estimated vs true")
    plot_joints(axes[1, 0], data)
    plot_joint_velocities(axes[1, 1], data)
    plot_condition(axes[1, 2], data)
    fig.suptitle(data.title)
    save(fig, "overview.png")
    return written


def plot_estimator_comparison(errors: dict[str, EstimatorErrors], path: str | Path, title: str) -> Path:
    """Translation and rotation error against the truth over time, one line per estimator, same images."""
    fig, (a_t, a_r) = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    for name, e in errors.items():
        a_t.plot(e.t, e.translation * 1000.0, label=name, linewidth=1.0)
        a_r.plot(e.t, np.degrees(e.rotation), label=name, linewidth=1.0)
    a_t.set_ylabel("translation error (mm)")
    a_r.set_ylabel("rotation error (deg)")
    a_r.set_xlabel("time (s)")
    for a in (a_t, a_r):
        a.grid(True, alpha=0.3)
        a.legend(loc="best", fontsize="small")
    fig.suptitle(title)
    return save_figure(fig, path, dpi=100)
