#!/usr/bin/env python3
"""Accuracy and speed of the pose estimators against OpenCV and the Cramér-Rao bound (issue 3).

    .venv/bin/python scripts/bench_estimation.py [--poses 500] [--trajectories 20] [--seed 0] [--quick]

Part A, single-frame: random poses (uniform rotation, depth 0.3-1.0 m, the whole cube in view), Gaussian
pixel noise sigma in {0, 0.5, 1, 2} px, the same images for every method: POSIT, refined POSIT, EPnP
(ours, through OpenCV) and OpenCV's SOLVEPNP_ITERATIVE and SOLVEPNP_SQPNP as baselines. Translation RMSE
(mm), rotation RMSE (deg, angle of R_est R_true^T), worst case, failures, and each RMSE as a ratio to
the Cramér-Rao bound (sqrt of the mean over the poses of the bound's trace).
Part B, smooth trajectories (6 s at 30 Hz, see evaluation.random_smooth_trajectory): the EKF against the
single-frame methods on the same frames, after the first second (convergence); NIS mean vs its dof.
Part C, latency per call on the same images, interleaved, as a ratio to cv2.solvePnP(SOLVEPNP_EPNP).
Prints a Markdown table and writes it to out/estimation_benchmark.md. Nothing here is a test.
"""

from __future__ import annotations

import argparse
import math
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from crs_common.metrics import pose_error
from crs_pose_estimation import (
    EstimationError,
    PoseEKF,
    cramer_rao_bound,
    epnp,
    make_estimator,
    posit,
    posit_refined,
    rotation_rmse_bound,
    translation_rmse_bound,
)
from crs_pose_estimation.estimator import DEFAULT_FLAG_REPROJECTION_PX
from crs_pose_estimation.evaluation import random_pose, random_smooth_trajectory
from crs_pose_estimation.ransac import posit_ransac
from crs_vision_sim.camera import PinholeCamera
from crs_vision_sim.object_model import CUBE_POINTS
from crs_vision_sim.sensor import image_features

SIGMAS = (0.0, 0.5, 1.0, 2.0)
FLAG_PX = DEFAULT_FLAG_REPROJECTION_PX  # the estimator interface flags estimates above this reprojection rms
CAMERA = PinholeCamera()
P_O = np.array(CUBE_POINTS)
K = CAMERA.K


def cv_solver(flag: int) -> Callable[[np.ndarray, np.ndarray, PinholeCamera], np.ndarray]:
    def solve(P: np.ndarray, uv: np.ndarray, camera: PinholeCamera) -> np.ndarray:
        ok, rvec, tvec = cv2.solvePnP(P, uv, camera.K, None, flags=flag)
        if not ok:
            raise RuntimeError("solvePnP failed")
        T = np.eye(4)
        T[:3, :3] = cv2.Rodrigues(rvec)[0]
        T[:3, 3] = tvec.ravel()
        return T

    return solve


SINGLE_FRAME: dict[str, Callable[[np.ndarray, np.ndarray, PinholeCamera], np.ndarray]] = {
    "posit": posit,
    "posit_refined": posit_refined,
    "epnp": epnp,
    "cv2 ITERATIVE": cv_solver(cv2.SOLVEPNP_ITERATIVE),
    "cv2 SQPNP": cv_solver(cv2.SOLVEPNP_SQPNP),
}


def reprojection_rms(T: np.ndarray, uv: np.ndarray) -> float:
    P_c = P_O @ T[:3, :3].T + T[:3, 3]
    uv_hat = P_c[:, :2] / P_c[:, 2:] * (CAMERA.fx, CAMERA.fy) + CAMERA.principal_point
    return math.sqrt(float(np.mean(np.sum((uv_hat - uv) ** 2, axis=1))))


def rmse(values: list[float]) -> float:
    return math.sqrt(float(np.mean(np.square(values)))) if values else math.nan


def part_a(n_poses: int, seed: int) -> tuple[list[str], dict[tuple[float, str], dict[str, float]]]:
    rng = np.random.default_rng(seed)
    poses = [random_pose(rng, CAMERA) for _ in range(n_poses)]
    results: dict[tuple[float, str], dict[str, float]] = {}
    lines = [
        f"### A. Single frame: {n_poses} random poses, depth 0.3-1.0 m, uniform rotation, all 8 points visible",
        "",
        "| sigma px | method | t RMSE mm | t / CRLB | t worst mm | R RMSE deg | R / CRLB | R worst deg | failures "
        f"| flagged (rms > {FLAG_PX:g} px) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for sigma in SIGMAS:
        noise_rng = np.random.default_rng([seed, int(sigma * 10)])
        images = [image_features(CAMERA, T, P_O, pixel_noise=sigma, rng=noise_rng) for T in poses]
        if sigma > 0:
            bounds = [cramer_rao_bound(T, P_O, CAMERA, sigma) for T in poses]
            crlb_t = math.sqrt(float(np.mean([translation_rmse_bound(C) ** 2 for C in bounds])))
            crlb_r = math.sqrt(float(np.mean([rotation_rmse_bound(C) ** 2 for C in bounds])))
            lines.append(f"| {sigma:g} | **CRLB** | {crlb_t * 1e3:.3f} | 1 | | {math.degrees(crlb_r):.4f} | 1 | | |")
        for name, solve in SINGLE_FRAME.items():
            et, er, fails, flagged = [], [], 0, 0
            for T, uv in zip(poses, images, strict=True):
                try:
                    T_est = solve(P_O, uv, CAMERA)
                except (EstimationError, RuntimeError, cv2.error):
                    fails += 1
                    continue
                flagged += reprojection_rms(T_est, uv) > FLAG_PX
                a, b = pose_error(T_est, T)
                et.append(a)
                er.append(b)
            row = {"t": rmse(et), "r": rmse(er), "t_max": max(et), "r_max": max(er), "fails": fails}
            results[(sigma, name)] = row
            if sigma > 0:
                rt, rr = f"{row['t'] / crlb_t:.3f}", f"{row['r'] / crlb_r:.3f}"
            else:
                rt = rr = "-"
            lines.append(
                f"| {sigma:g} | {name} | {row['t'] * 1e3:.3g} | {rt} | {row['t_max'] * 1e3:.3g} | "
                f"{math.degrees(row['r']):.3g} | {rr} | {math.degrees(row['r_max']):.3g} | {fails} | {flagged} |"
            )
    return lines, results


def part_b(n_traj: int, seed: int, skip_s: float = 1.0) -> tuple[list[str], dict[tuple[float, str], dict[str, float]]]:
    rng = np.random.default_rng(seed + 1000)
    trajs = [random_smooth_trajectory(rng, CAMERA) for _ in range(n_traj)]
    results: dict[tuple[float, str], dict[str, float]] = {}
    lines = [
        f"### B. Smooth trajectories: {n_traj} paths of 6 s at 30 Hz (RMSE over frames after {skip_s:g} s)",
        "",
        "| sigma px | method | t RMSE mm | t / POSIT | t worst mm | R RMSE deg | R / POSIT | R worst deg "
        "| NIS mean (dof) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for sigma in SIGMAS:
        noise_rng = np.random.default_rng([seed, 77, int(sigma * 10)])
        errs: dict[str, tuple[list[float], list[float]]] = {n: ([], []) for n in [*SINGLE_FRAME, "ekf"]}
        nis_all: list[float] = []
        dof: list[int] = []
        for traj in trajs:
            ekf = make_estimator("ekf", CAMERA, P_O, pixel_sigma=max(sigma, 0.05))
            for k, (stamp, T) in enumerate(zip(traj.stamps, traj.T_camera_object, strict=True)):
                uv = image_features(CAMERA, T, P_O, pixel_noise=sigma, rng=noise_rng)
                est = ekf.estimate(uv, float(stamp))
                if stamp < skip_s:
                    continue
                if k and est.nis is not None:
                    nis_all.append(est.nis)
                    dof.append(2 * est.n_points)
                a, b = pose_error(est.T_camera_object, T)
                errs["ekf"][0].append(a)
                errs["ekf"][1].append(b)
                for name, solve in SINGLE_FRAME.items():
                    try:
                        a, b = pose_error(solve(P_O, uv, CAMERA), T)
                    except (EstimationError, RuntimeError, cv2.error):
                        continue
                    errs[name][0].append(a)
                    errs[name][1].append(b)
        base_t, base_r = rmse(errs["posit"][0]), rmse(errs["posit"][1])
        for name, (et, er) in errs.items():
            row = {"t": rmse(et), "r": rmse(er), "t_max": max(et), "r_max": max(er)}
            results[(sigma, name)] = row
            nis = f"{np.mean(nis_all):.2f} ({np.mean(dof):.0f})" if name == "ekf" else ""
            if name == "ekf":
                row["nis"] = float(np.mean(nis_all))
                row["dof"] = float(np.mean(dof))
            ratio_t = f"{row['t'] / base_t:.3f}" if base_t > 0 else "-"
            ratio_r = f"{row['r'] / base_r:.3f}" if base_r > 0 else "-"
            lines.append(
                f"| {sigma:g} | {name} | {row['t'] * 1e3:.3g} | {ratio_t} | {row['t_max'] * 1e3:.3g} | "
                f"{math.degrees(row['r']):.3g} | {ratio_r} | {math.degrees(row['r_max']):.3g} | {nis} |"
            )
    return lines, results


def part_c(n_images: int, seed: int, rounds: int = 7) -> list[str]:
    rng = np.random.default_rng(seed + 2000)
    poses = [random_pose(rng, CAMERA) for _ in range(n_images)]
    images = [image_features(CAMERA, T, P_O, pixel_noise=1.0, rng=rng) for T in poses]
    traj = random_smooth_trajectory(rng, CAMERA, duration=n_images / 30.0)
    seq = [image_features(CAMERA, T, P_O, pixel_noise=1.0, rng=rng) for T in traj.T_camera_object]

    def cv_raw(flag: int) -> Callable[[], None]:
        def run() -> None:
            for uv in images:
                cv2.solvePnP(P_O, uv, K, None, flags=flag)

        return run

    def ours(fn: Callable[..., object]) -> Callable[[], None]:
        def run() -> None:
            for uv in images:
                fn(P_O, uv, CAMERA)

        return run

    def ekf_updates() -> None:
        f = PoseEKF(CAMERA, P_O)
        f.reset(traj.T_camera_object[0], 0.0)
        for k, uv in enumerate(seq[1:], start=1):
            f.update(uv, k / 30.0)

    def ekf_estimator() -> None:
        e = make_estimator("ekf", CAMERA, P_O)
        e.reset(traj.T_camera_object[0], 0.0)
        for k, uv in enumerate(seq[1:], start=1):
            e.estimate(uv, k / 30.0)

    posit_est = make_estimator("posit", CAMERA, P_O)

    def posit_estimator() -> None:
        for uv in images:
            posit_est.estimate(uv, 0.0)

    cases: dict[str, tuple[Callable[[], None], int]] = {
        "cv2.solvePnP EPNP (raw call, the baseline)": (cv_raw(cv2.SOLVEPNP_EPNP), len(images)),
        "cv2.solvePnP ITERATIVE (raw)": (cv_raw(cv2.SOLVEPNP_ITERATIVE), len(images)),
        "cv2.solvePnP SQPNP (raw)": (cv_raw(cv2.SOLVEPNP_SQPNP), len(images)),
        "posit()": (ours(posit), len(images)),
        "make_estimator('posit').estimate()": (posit_estimator, len(images)),
        "epnp() (ours: validation + cv2 + checks)": (ours(epnp), len(images)),
        "posit_refined()": (ours(posit_refined), len(images)),
        "posit_ransac() (no outlier: one hypothesis + refit)": (ours(posit_ransac), len(images)),
        "PoseEKF.update()": (ekf_updates, len(seq) - 1),
        "make_estimator('ekf').estimate()": (ekf_estimator, len(seq) - 1),
    }
    best = {name: math.inf for name in cases}
    for _ in range(rounds):  # interleaved rounds; the minimum per case is the least disturbed
        for name, (fn, n) in cases.items():
            t0 = time.perf_counter()
            fn()
            best[name] = min(best[name], (time.perf_counter() - t0) / n)
    base = best["cv2.solvePnP EPNP (raw call, the baseline)"]
    ours_epnp = best["epnp() (ours: validation + cv2 + checks)"]
    lines = [
        f"### C. Latency per call ({n_images} images, sigma = 1 px, best of {rounds} interleaved rounds)",
        "",
        "| call | us per call | / cv2 EPNP raw | / our epnp() |",
        "|---|---|---|---|",
    ]
    for name, t in best.items():
        lines.append(f"| {name} | {t * 1e6:.1f} | {t / base:.2f} | {t / ours_epnp:.2f} |")
    return lines


def machine() -> str:
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import os

    return (
        f"{cpu}, {os.cpu_count()} logical cores (shared), {platform.system()} {platform.release()}, "
        f"Python {platform.python_version()}, NumPy {np.__version__}, OpenCV {cv2.__version__}"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--poses", type=int, default=500)
    ap.add_argument("--trajectories", type=int, default=20)
    ap.add_argument("--latency-images", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="small sizes, for a smoke run")
    ap.add_argument("--out", type=Path, default=Path("out/estimation_benchmark.md"))
    args = ap.parse_args(argv)
    if args.quick:
        args.poses, args.trajectories, args.latency_images = 60, 3, 60
    t0 = time.time()
    a_lines, _ = part_a(args.poses, args.seed)
    b_lines, _ = part_b(args.trajectories, args.seed)
    c_lines = part_c(args.latency_images, args.seed)
    text = "\n".join(
        [
            "## Pose estimation benchmark",
            "",
            f"Machine: {machine()}. Seed {args.seed}; `{' '.join(['scripts/bench_estimation.py', *sys.argv[1:]])}`"
            f" ({time.time() - t0:.0f} s).",
            "",
            *a_lines,
            "",
            *b_lines,
            "",
            *c_lines,
            "",
        ]
    )
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
