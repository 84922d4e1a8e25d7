#!/usr/bin/env python3
"""Cost of the hot-path cores in EPnP units (issue 12): best of several interleaved rounds, same run.

    .venv/bin/python scripts/bench_cores.py [--rounds 7] [--calls 300] [--quick] [--only TEXT] [--out ...]

The unit is one ``cv2.solvePnP(..., SOLVEPNP_EPNP)`` on the cube's 8 points (DESIGN.md section 7), timed in
the same rounds as every call below, so the ratios hold on any machine. Each case runs ``--calls`` calls on
prepared inputs (random configurations inside the joint limits, random poses with the cube in view, 1 px
noise); the per-call time of a case is the best round. Targets (issue 12):

| case | target, EPnP units |
|---|---|
| ``forward_kinematics(q)`` + ``jacobian(q)`` (public API, validated) | 0.5 |
| ``thetau`` (the hot-path closed form) | 0.1 |
| one full control step ``PBVSController.step`` (error, law, safety layer) | 1.5 |
| ``posit(P, uv, camera)`` | 0.7 |
| ``PoseEKF.update`` | 1.2 |
| ``run_closed_loop`` of the default scenario (2000 steps, 600 frames), in total | 4000 |

Prints a Markdown table (us per call, EPnP units, target, ratio to target) and writes it to ``--out``.
Exit code 1 with ``--check`` when a case is over its target. Nothing here is a test.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

import crs_robot_sim.kinematics as kin
from crs_common.se3 import thetau, thetau_values
from crs_pbvs.control import ControllerConfig, PBVSController, joint_velocities, pbvs_error
from crs_pbvs.experiment.closed_loop import run_closed_loop
from crs_pbvs.experiment.scenario import load_scenario
from crs_pose_estimation import PoseEKF, posit
from crs_pose_estimation.evaluation import random_pose, random_smooth_trajectory
from crs_vision_sim.camera import PinholeCamera
from crs_vision_sim.object_model import CUBE_POINTS
from crs_vision_sim.sensor import image_features

CAMERA = PinholeCamera()
P_O = np.array(CUBE_POINTS)
EPNP = "cv2.solvePnP EPNP (the unit)"


def cases(n: int, seed: int) -> tuple[dict[str, tuple[Callable[[], object], int]], dict[str, float]]:
    """The timed cases ``{name: (run, calls per run)}`` and their targets (EPnP units per call)."""
    rng = np.random.default_rng(seed)
    lo, hi = kin.JOINT_LIMITS[:, 0], kin.JOINT_LIMITS[:, 1]
    qs = [lo + (hi - lo) * rng.random(5) for _ in range(n)]
    poses = [random_pose(rng, CAMERA) for _ in range(n)]
    images = [image_features(CAMERA, T, P_O, pixel_noise=1.0, rng=rng) for T in poses]
    rotations = [T[:3, :3].copy() for T in poses]
    rot_rows = [tuple(R.ravel().tolist()) for R in rotations]
    scenario = load_scenario()
    T_Cd_O = scenario.T_cameradesired_object
    T_E_C = scenario.T_tool0_camera
    # control steps along a servo: configurations near the default start, estimates near the desired view
    q0 = np.asarray(scenario.initial_joint_positions)
    q_servo = [q0 + 0.05 * rng.standard_normal(5) for _ in range(n)]
    T_servo = [scenario.T_camera_object_at(q) for q in q_servo]
    errors = [pbvs_error(T, T_Cd_O, T_E_C) for T in T_servo]
    cfg = ControllerConfig()
    traj = random_smooth_trajectory(rng, CAMERA, duration=n / 30.0)
    seq = [image_features(CAMERA, T, P_O, pixel_noise=1.0, rng=rng) for T in traj.T_camera_object]

    def epnp_raw() -> None:
        for uv in images:
            cv2.solvePnP(P_O, uv, CAMERA.K, None, flags=cv2.SOLVEPNP_EPNP)

    def fk_jac() -> None:
        for q in qs:
            kin.forward_kinematics(q)
            kin.jacobian(q)

    def fk_jac_together() -> None:
        for q in qs:
            kin.forward_kinematics_and_jacobian(q)

    def fk_jac_textbook() -> None:
        for q in qs:
            kin.link_frames(q)[-1]
            kin.jacobian_from_frames(q)

    def thetau_kernel() -> None:
        for r in rot_rows:
            thetau_values(*r)

    def thetau_public() -> None:
        for R in rotations:
            thetau(R)

    def thetau_scipy() -> None:
        from scipy.spatial.transform import Rotation

        for R in rotations:
            Rotation.from_matrix(R).as_rotvec()

    def control_step() -> None:
        c = PBVSController(cfg, T_Cd_O, T_E_C)
        c.reset(0.0)
        for k, (q, T) in enumerate(zip(q_servo, T_servo, strict=True)):
            c.step(q, T, k * 0.01)

    def law_only() -> None:
        for q, e in zip(q_servo, errors, strict=True):
            joint_velocities(q, e, cfg)

    def posit_calls() -> None:
        for uv in images:
            posit(P_O, uv, CAMERA)

    def ekf_updates() -> None:
        f = PoseEKF(CAMERA, P_O)
        f.reset(traj.T_camera_object[0], 0.0)
        for k, uv in enumerate(seq[1:], start=1):
            f.update(uv, k / 30.0)

    table: dict[str, tuple[Callable[[], object], int]] = {
        EPNP: (epnp_raw, len(images)),
        "forward_kinematics(q) + jacobian(q)": (fk_jac, len(qs)),
        "forward_kinematics_and_jacobian(q)": (fk_jac_together, len(qs)),
        "textbook DH product (link_frames + jacobian_from_frames)": (fk_jac_textbook, len(qs)),
        "thetau_values (closed form, hot path)": (thetau_kernel, len(rot_rows)),
        "thetau(R) (validated)": (thetau_public, len(rotations)),
        "scipy Rotation.from_matrix(R).as_rotvec()": (thetau_scipy, len(rotations)),
        "PBVSController.step (error + law + safety)": (control_step, len(q_servo)),
        "joint_velocities(q, e) (law + safety)": (law_only, len(q_servo)),
        "posit(P, uv, camera)": (posit_calls, len(images)),
        "PoseEKF.update(uv, t)": (ekf_updates, len(seq) - 1),
        "run_closed_loop(default scenario), whole run": (lambda: run_closed_loop(scenario), 1),
    }
    targets = {
        "forward_kinematics(q) + jacobian(q)": 0.5,
        "thetau_values (closed form, hot path)": 0.1,
        "PBVSController.step (error + law + safety)": 1.5,
        "posit(P, uv, camera)": 0.7,
        "PoseEKF.update(uv, t)": 1.2,
        "run_closed_loop(default scenario), whole run": 4000.0,
    }
    return table, targets


def measure(table: dict[str, tuple[Callable[[], object], int]], rounds: int) -> dict[str, float]:
    """Best per-call time (s) of each case over ``rounds`` interleaved rounds."""
    best = dict.fromkeys(table, math.inf)
    for _ in range(rounds):
        for name, (fn, calls) in table.items():
            t0 = time.perf_counter()
            fn()
            best[name] = min(best[name], (time.perf_counter() - t0) / calls)
    return best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--calls", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="2 rounds of 40 calls, for a smoke run")
    ap.add_argument("--check", action="store_true", help="exit 1 when a case is over its target")
    ap.add_argument("--out", type=Path, default=Path("out/cores_benchmark.md"))
    ap.add_argument(
        "--only", metavar="TEXT", action="append", help="run only the cases whose name contains TEXT (repeatable; "
        "the EPnP unit always runs)",
    )  # fmt: skip
    args = ap.parse_args(argv)
    if args.quick:
        args.rounds, args.calls = 2, 40
    table, targets = cases(args.calls, args.seed)
    if args.only:
        chosen = {name: case for name, case in table.items() if name == EPNP or any(t in name for t in args.only)}
        if len(chosen) == 1:
            valid = ", ".join(n for n in table if n != EPNP)
            ap.error(f"--only {args.only}: expected part of a case name, valid: {valid}")
        table = chosen
    best = measure(table, args.rounds)
    unit = best[EPNP]
    lines = [
        f"## Hot-path cores in EPnP units ({args.calls} calls per case, best of {args.rounds} interleaved rounds)",
        "",
        f"EPnP unit in this run: {unit * 1e6:.2f} us.",
        "",
        "| call | us per call | EPnP units | target | ratio to target |",
        "|---|---|---|---|---|",
    ]
    over = []
    for name, t in best.items():
        units = t / unit
        target = targets.get(name)
        if target is None:
            lines.append(f"| {name} | {t * 1e6:.2f} | {units:.3g} | | |")
            continue
        ratio = units / target
        if ratio > 1:
            over.append(name)
        lines.append(
            f"| {name} | {t * 1e6:.2f} | {units:.3g} | <= {target:g} | {ratio:.2f} {'OVER' if ratio > 1 else 'ok'} |"
        )
    text = "\n".join([*lines, ""])
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    if over:
        print(f"over target: {', '.join(over)}", file=sys.stderr)
    return 1 if over and args.check else 0


if __name__ == "__main__":
    raise SystemExit(main())
