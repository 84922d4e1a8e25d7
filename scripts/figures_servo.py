#!/usr/bin/env python3
"""The paper's Figures 11-16 as PNG: each relative-pose component of ``T_camera_object``, desired vs current.

Runs the ROS-free closed loop (:func:`crs_pbvs.experiment.closed_loop.run_closed_loop`) of a scenario
(default: the paper's servo experiment) once per estimator (default: POSIT and EPnP, the two the paper
compares) and writes ``fig11_x.png`` ... ``fig16_yaw.png`` into ``--out`` (default ``out/figures_servo``),
one figure per component with the desired value and the current (true) value of each run, as the
paper's figures. ``--all`` also writes each run's full figure set (:func:`crs_pbvs.experiment.plots.make_figures`)
into a sub-directory named after the estimator. Angles are the ZYX Euler angles of eq. (1), unwrapped
over time (the default view has phi near +-180 deg).

``--random N`` also prints, per estimator, the outcome from N random initial configurations (inside
the joint limits, the cube in view, seeded), the default scenario with 1 px of noise (final error and
the command's RMS over the last 5 s), and the cost of one control step against a baseline measured in
the same run (the bare pseudo-inverse law ``pinv(J) blockdiag(R_B_Ed) (-lambda e)`` without the safety
layer).

    .venv/bin/python scripts/figures_servo.py [--scenario FILE] [--estimators posit epnp ...] [--out DIR] [--all]
        [--random N]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from crs_common.se3 import T_to_euler, tu_to_T
from crs_pbvs.control import compute_command, pbvs_error
from crs_pbvs.experiment.closed_loop import ClosedLoopRun, random_initial_configurations, run_closed_loop
from crs_pbvs.experiment.plots import POSE_LABELS, RunData, make_figures
from crs_pbvs.experiment.scenario import Scenario, ScenarioError, load_scenario
from crs_pose_estimation import ESTIMATOR_NAMES
from crs_robot_sim import kinematics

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
    w = np.array([T_to_euler(T) for T in T_camera_object]).reshape(-1, 6)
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


def summary(scenario: Scenario, estimators: list[str], count: int, seed: int = 2024) -> list[str]:
    """Lines of the ``--random`` table (see the module docstring)."""
    lines = [f"{count} random initial configurations (seed {seed}), noise-free, duration {scenario.duration:g} s:"]
    qs = random_initial_configurations(scenario, count, np.random.default_rng(seed))
    for name in estimators:
        results = [
            run_closed_loop(scenario.replace(initial_joint_positions=q.tolist()), estimator=name).result for q in qs
        ]
        ok = [r for r in results if r.converged]
        times = [r.time_to_converge for r in ok if r.time_to_converge is not None]
        lines.append(
            f"  {name:14s} converged {len(ok)}/{count}"
            + (f", time to converge median {np.median(times):.2f} s, max {np.max(times):.2f} s" if times else "")
            + f", joint limit hit in {sum(r.hit_joint_limit for r in results)}, object left the image in "
            f"{sum(r.left_image for r in results)}, ||e||^2 increased in "
            f"{sum(r.lyapunov_increases > 0 for r in results)}"
        )
    lines.append("default scenario with 1 px of noise (seed 0), over the last 5 s:")
    for name in estimators:
        run = run_closed_loop(scenario.replace(pixel_noise=1.0, seed=0), estimator=name)
        tr = run.trajectory
        late = tr.t >= tr.t[-1] - 5.0
        e = tr.true_error[late]
        rms = float(np.sqrt(np.mean(np.sum(tr.qdot_command[late] ** 2, axis=1))))
        ttc = run.result.true_time_to_converge
        lines.append(
            f"  {name:14s} true error within tolerance from "
            + ("never" if ttc is None else f"{ttc:.2f} s")
            + f"; max {np.max(np.linalg.norm(e[:, :3], axis=1)) * 1e3:.3f} mm, "
            f"{np.degrees(np.max(np.linalg.norm(e[:, 3:], axis=1))):.3f} deg; command RMS {rms:.2e} rad/s "
            f"(peak {np.max(np.abs(tr.qdot_command)):.3f}); object left the image: {run.result.left_image}"
        )
    # cost of one step of the law against the bare pseudo-inverse law, measured here and now
    q = np.asarray(scenario.initial_joint_positions)
    e = pbvs_error(scenario.T_camera_object_at(q), scenario.T_cameradesired_object, scenario.T_tool0_camera)

    def bare() -> None:
        R_B_Ed = kinematics.forward_kinematics(q)[:3, :3] @ tu_to_T(e)[:3, :3].T
        twist = -scenario.gain * np.concatenate([R_B_Ed @ e[:3], R_B_Ed @ e[3:]])
        np.linalg.pinv(kinematics.jacobian(q)) @ twist

    def ours() -> None:
        compute_command(q, e)

    best = {}
    for label, fn in (("bare", bare), ("ours", ours)):
        runs = []
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(200):
                fn()
            runs.append((time.perf_counter() - t0) / 200)
        best[label] = min(runs)
    lines.append(
        f"one control step: {best['ours'] * 1e6:.0f} us, {best['ours'] / best['bare']:.1f} x the bare pseudo-inverse "
        f"law ({best['bare'] * 1e6:.0f} us) measured in this run"
    )
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=None, help="scenario YAML (default: the paper's)")
    parser.add_argument("--estimators", nargs="+", default=["posit", "epnp"], choices=ESTIMATOR_NAMES)
    parser.add_argument("--out", type=Path, default=Path("out/figures_servo"), help="output directory")
    parser.add_argument("--all", action="store_true", help="also write every run's full figure set")
    parser.add_argument("--random", type=int, default=0, metavar="N", help="also print the N-random-start summary")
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
    if args.random > 0:
        for line in summary(scenario, args.estimators, args.random):
            print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
