#!/usr/bin/env python3
"""The paper's Figures 11-16 as PNG: each relative-pose component of ``T_camera_object``, desired vs current.

Runs the ROS-free closed loop (:func:`crs_pbvs.experiment.closed_loop.run_closed_loop`) of a scenario
(default: the paper's servo experiment) once per estimator (default: POSIT and EPnP, the two the paper
compares) and writes ``fig11_x.png`` ... ``fig16_yaw.png`` into ``--out`` (default ``out/figures_servo``),
one figure per component with the desired value and the current (true) value of each run, as the
paper's figures. ``--all`` also writes each run's full figure set (:func:`crs_pbvs.experiment.plots.make_figures`)
into a sub-directory named after the estimator. Angles are the ZYX Euler angles of eq. (1), unwrapped
over time (the default view has phi near +-180 deg).

    .venv/bin/python scripts/figures_servo.py [--scenario FILE] [--estimators posit epnp ...] [--out DIR] [--all]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from crs_pbvs.experiment.closed_loop import ClosedLoopRun, run_closed_loop
from crs_pbvs.experiment.plots import POSE_LABELS, RunData, make_figures
from crs_pbvs.experiment.scenario import ScenarioError, load_scenario
from crs_pose_estimation import ESTIMATOR_NAMES
from crs_robot_sim.transforms import T_to_pose

FIGURES = (
    (11, "x", "x axis component of the relative translation vector"),
    (12, "y", "y axis component of the relative translation vector"),
    (13, "z", "z axis component of the relative translation vector"),
    (14, "roll", "roll angle of the relative pose"),
    (15, "pitch", "pitch angle of the relative pose"),
    (16, "yaw", "yaw angle of the relative pose"),
)
_SCALE = np.array([1000.0, 1000.0, 1000.0, 180 / np.pi, 180 / np.pi, 180 / np.pi])


def pose_series(T_camera_object: np.ndarray) -> np.ndarray:
    """(K, 6) [x, y, z (mm), phi, alpha, psi (deg)] of a (K, 4, 4) series, angles unwrapped over time."""
    w = np.array([T_to_pose(T) for T in T_camera_object]).reshape(-1, 6)
    w[:, 3:] = np.unwrap(w[:, 3:], axis=0)
    return w * _SCALE


def _near(angle: np.ndarray, reference: float) -> np.ndarray:
    """Shift an unwrapped angle series (deg) by whole turns so that it ends nearest ``reference``."""
    turns = np.round((angle[-1] - reference) / 360.0) if len(angle) else 0.0
    return angle - 360.0 * turns


def write_paper_figures(runs: dict[str, ClosedLoopRun], out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    first = next(iter(runs.values()))
    desired = pose_series(first.T_cameradesired_object[None])[0]
    written = []
    for i, (number, short, what) in enumerate(FIGURES):
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for name, run in runs.items():
            tr = run.trajectory
            current = pose_series(tr.T_camera_object_true)[:, i]
            if i >= 3:
                current = _near(current, desired[i])
            ax.plot(tr.t_camera, current, label=f"current ({name})")
        ax.axhline(desired[i], color="k", linestyle="--", label="desired")
        ax.set_xlabel("time (s)")
        ax.set_ylabel(POSE_LABELS[i])
        ax.set_title(f"Figure {number}: the desired and the current {what} through PBVS", fontsize="medium")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize="small")
        fig.tight_layout()
        path = out / f"fig{number}_{short}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(path)
    return written


def run_data(run: ClosedLoopRun, label: str) -> RunData:
    tr = run.trajectory
    ok = np.isfinite(tr.T_camera_object_estimated).all(axis=(1, 2))
    return RunData(
        t_error=tr.t,
        error=np.where(np.isfinite(tr.error), tr.error, np.nan),
        t_true=tr.t_camera,
        T_true=tr.T_camera_object_true,
        t_estimate=tr.t_camera[ok],
        T_estimate=tr.T_camera_object_estimated[ok],
        estimator_label=label,
        t_features=tr.t_camera,
        features=tr.features,
        t_joints=tr.t,
        q=tr.q,
        qdot=tr.qdot,
        T_desired=run.T_cameradesired_object,
        title=f"PBVS closed loop ({label})",
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=None, help="scenario YAML (default: the paper's)")
    parser.add_argument("--estimators", nargs="+", default=["posit", "epnp"], choices=ESTIMATOR_NAMES)
    parser.add_argument("--out", type=Path, default=Path("out/figures_servo"), help="output directory")
    parser.add_argument("--all", action="store_true", help="also write every run's full figure set")
    args = parser.parse_args(argv)
    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        print(f"figures_servo: {exc}", file=sys.stderr)
        return 2
    runs = {name: run_closed_loop(scenario, estimator=name) for name in args.estimators}
    written = write_paper_figures(runs, args.out)
    if args.all:
        for name, run in runs.items():
            written += make_figures(run_data(run, name), args.out / name)
    for name, run in runs.items():
        r = run.result
        ttc = "never" if r.time_to_converge is None else f"{r.time_to_converge:.2f} s"
        print(
            f"{name}: converged {r.converged} in {ttc}; final error {r.final_translation_error * 1e3:.3f} mm, "
            f"{np.degrees(r.final_rotation_error):.3f} deg; object left the image: {r.left_image}"
        )
    for path in written:
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
