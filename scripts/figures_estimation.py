#!/usr/bin/env python3
"""The paper's Figures 5-10: each pose component true / POSIT / EKF along a specified camera path.

    .venv/bin/python scripts/figures_estimation.py [--sigma 1.0] [--seed 0] [--out out/figures_estimation]

The path (our choice; the paper does not give its own): the camera approaches and circles the cube over
10 s, imaged at 30 Hz with the paper's camera and perspective projection (eq. (2)) and Gaussian pixel
noise ``sigma`` px. In ``T_camera_object`` terms (x, y, z m; ZYX Euler angles phi, alpha, psi of eq. (1)):

    x(t) = 0.05 sin(2 pi t / 10),  y(t) = -0.03 + 0.04 sin(2 pi t / 7),  z(t) = 0.65 - 0.25 t / 10,
    phi(t) = 0.3 sin(2 pi t / 8),  alpha(t) = 0.4 sin(2 pi t / 12),  psi(t) = 0.2 + 0.3 sin(2 pi t / 9)

(a smooth approach from 0.65 m to 0.40 m with a slow sway in every component). POSIT (eqs. (8)-(14))
estimates every frame alone; the EKF (eqs. (15)-(23), default physical tuning) starts from a refined
POSIT solve of the first frame. Writes ``fig05_x.png`` ... ``fig10_psi.png``, ``overview.png`` and
``summary.md`` (RMSE per component) to the output folder.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from crs_common.se3 import euler_zyx, make_T, rotation_zyx
from crs_pose_estimation import make_estimator, posit
from crs_vision_sim.camera import PinholeCamera
from crs_vision_sim.object_model import CUBE_POINTS
from crs_vision_sim.sensor import image_features

COMPONENTS = (
    ("fig05_x", "translation x", "m", 1.0),
    ("fig06_y", "translation y", "m", 1.0),
    ("fig07_z", "translation z", "m", 1.0),
    ("fig08_phi", "angle phi (Rz of eq. (1); paper: roll)", "deg", 180 / math.pi),
    ("fig09_alpha", "angle alpha (Ry; paper: pitch)", "deg", 180 / math.pi),
    ("fig10_psi", "angle psi (Rx; paper: yaw)", "deg", 180 / math.pi),
)


def path(stamps: np.ndarray) -> np.ndarray:
    """The specified path (K,6): [x, y, z, phi, alpha, psi] of T_camera_object, see the module docstring."""
    s = stamps
    return np.column_stack(
        [
            0.05 * np.sin(2 * np.pi * s / 10),
            -0.03 + 0.04 * np.sin(2 * np.pi * s / 7),
            0.65 - 0.25 * s / 10,
            0.3 * np.sin(2 * np.pi * s / 8),
            0.4 * np.sin(2 * np.pi * s / 12),
            0.2 + 0.3 * np.sin(2 * np.pi * s / 9),
        ]
    )


def pose_vector(T: np.ndarray) -> np.ndarray:
    return np.array([*T[:3, 3], *euler_zyx(T[:3, :3])])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sigma", type=float, default=1.0, help="pixel noise standard deviation, px")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=30.0)
    ap.add_argument("--out", type=Path, default=Path("out/figures_estimation"))
    args = ap.parse_args(argv)
    camera = PinholeCamera()
    P_o = np.array(CUBE_POINTS)
    rng = np.random.default_rng(args.seed)
    stamps = np.arange(round(args.duration * args.rate)) / args.rate
    truth = path(stamps)
    ekf = make_estimator("ekf", camera, P_o, pixel_sigma=max(args.sigma, 0.05))
    est_posit, est_ekf = np.empty_like(truth), np.empty_like(truth)
    for k, (stamp, w) in enumerate(zip(stamps, truth, strict=True)):
        T_true = make_T(rotation_zyx(*w[3:]), w[:3])
        uv = image_features(camera, T_true, P_o, pixel_noise=args.sigma, rng=rng)
        est_posit[k] = pose_vector(posit(P_o, uv, camera))
        est_ekf[k] = pose_vector(ekf.estimate(uv, float(stamp)).T_camera_object)
    args.out.mkdir(parents=True, exist_ok=True)
    fig_all, axes = plt.subplots(3, 2, figsize=(12, 10), sharex=True)
    lines = [
        f"# Figures 5-10: sigma = {args.sigma:g} px, {len(stamps)} frames at {args.rate:g} Hz",
        "",
        "| component | POSIT RMSE | EKF RMSE (after 1 s) | EKF / POSIT |",
        "|---|---|---|---|",
    ]
    settle = stamps >= 1.0
    for j, (stem, label, unit, scale) in enumerate(COMPONENTS):
        ys = [truth[:, j] * scale, est_posit[:, j] * scale, est_ekf[:, j] * scale]
        e_p = math.sqrt(float(np.mean((est_posit[settle, j] - truth[settle, j]) ** 2))) * scale
        e_k = math.sqrt(float(np.mean((est_ekf[settle, j] - truth[settle, j]) ** 2))) * scale
        lines.append(f"| {label} | {e_p:.4g} {unit} | {e_k:.4g} {unit} | {e_k / e_p:.2f} |")
        for ax in (plt.figure(figsize=(8, 4.5)).gca(), axes.flat[j]):
            ax.plot(stamps, ys[1], ".", ms=3, color="tab:orange", label="POSIT")
            ax.plot(stamps, ys[2], "-", lw=1.5, color="tab:blue", label="EKF")
            ax.plot(stamps, ys[0], "--", lw=1.5, color="black", label="true")
            ax.set_ylabel(f"{label.split(' (')[0]} [{unit}]")
            ax.set_xlabel("time [s]")
            ax.grid(True, alpha=0.3)
            ax.legend(loc="best", fontsize=8)
            if ax is not axes.flat[j]:
                ax.set_title(
                    f"Fig. {5 + j}: {label} of T_camera_object, true / POSIT / EKF (sigma = {args.sigma:g} px)\n"
                    f"RMSE after 1 s: POSIT {e_p:.3g} {unit}, EKF {e_k:.3g} {unit}",
                    fontsize=9,
                )
                ax.figure.tight_layout()
                ax.figure.savefig(args.out / f"{stem}.png", dpi=110)
                plt.close(ax.figure)
    fig_all.suptitle(f"Pose of the object in the camera frame: true / POSIT / EKF, sigma = {args.sigma:g} px")
    fig_all.tight_layout()
    fig_all.savefig(args.out / "overview.png", dpi=100)
    plt.close(fig_all)
    (args.out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"figures written to {args.out}/")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
