"""Figures of a sweep: convergence rate, and the distributions of the final errors, per estimator and noise level.

Input is the results rows (dicts, as in ``results.parquet``); output is PNG files (Agg backend).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np


def _groups(rows: Sequence[dict[str, Any]]) -> tuple[list[str], list[Any], dict[tuple[str, str], list[dict[str, Any]]]]:
    """Estimators, noise levels (px) and the rows of each (estimator, noise) pair, in order of appearance."""
    estimators: list[str] = []
    noises: list[Any] = []
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        name = str(r.get("estimator") or r.get("_estimator"))
        noise = r.get("pixel_noise", r.get("_pixel_noise"))
        if name not in estimators:
            estimators.append(name)
        if noise not in noises:
            noises.append(noise)
        groups.setdefault((name, json.dumps(noise)), []).append(r)
    return estimators, noises, groups


def plot_convergence_rate(rows: Sequence[dict[str, Any]], path: Path, title: str = "sweep") -> Path:
    """Grouped bars: the share of cases that converged, per estimator (bars) and pixel noise level (groups)."""
    estimators, noises, groups = _groups(rows)
    fig, ax = plt.subplots(figsize=(max(6.0, 1.2 * len(noises) * len(estimators) + 2), 4.2))
    width = 0.8 / len(estimators)
    x = np.arange(len(noises))
    for k, name in enumerate(estimators):
        rates, counts = [], []
        for noise in noises:
            members = groups.get((name, json.dumps(noise)), [])
            counts.append(len(members))
            rates.append(100.0 * sum(bool(m["converged"]) for m in members) / len(members) if members else math.nan)
        bars = ax.bar(x + (k - (len(estimators) - 1) / 2) * width, rates, width, label=name)
        for bar, rate, n in zip(bars, rates, counts, strict=True):
            if n:
                ax.annotate(f"{rate:.0f}%\nn={n}", (bar.get_x() + bar.get_width() / 2, bar.get_height()),
                            ha="center", va="bottom", fontsize=7)
    ax.set_xticks(x, [f"{n:g} px" if isinstance(n, int | float) else str(n) for n in noises])
    ax.set_xlabel("pixel noise (standard deviation)")
    ax.set_ylabel("converged (%)")
    ax.set_ylim(0, 115)
    ax.set_title(f"{title}: convergence rate")
    ax.legend(title="estimator", fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_final_errors(rows: Sequence[dict[str, Any]], path: Path, title: str = "sweep") -> Path:
    """Box plots of the final translation (mm) and rotation (deg) errors, per (estimator, noise level),
    on a log scale, every case drawn as a dot over its box (cases that never converged too)."""
    estimators, noises, groups = _groups(rows)
    labels, trans, rots = [], [], []
    for noise in noises:
        for name in estimators:
            members = groups.get((name, json.dumps(noise)), [])
            if not members:
                continue
            labels.append(f"{name}\n{noise:g} px" if isinstance(noise, int | float) else f"{name}\n{noise}")
            trans.append([m["final_translation_error_m"] * 1000 for m in members])
            rots.append([math.degrees(m["final_rotation_error_rad"]) for m in members])
    fig, axes = plt.subplots(2, 1, figsize=(max(6.0, 0.9 * len(labels) + 2), 7), sharex=True)
    for ax, data, unit in ((axes[0], trans, "final |t| (mm)"), (axes[1], rots, "final theta (deg)")):
        finite = [[v for v in d if math.isfinite(v) and v > 0] or [math.nan] for d in data]
        ax.boxplot(finite, showfliers=False)
        for i, d in enumerate(finite, start=1):
            ax.plot(np.full(len(d), i) + np.linspace(-0.15, 0.15, len(d)), d, ".", alpha=0.5, markersize=4)
        ax.set_yscale("log")
        ax.set_ylabel(unit)
        ax.grid(axis="y", alpha=0.3, which="both")
    axes[1].set_xticks(range(1, len(labels) + 1), labels, fontsize=8)
    axes[0].set_title(f"{title}: final errors per estimator and noise level")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def make_sweep_figures(rows: Sequence[dict[str, Any]], folder: Path, base: dict[str, Any], title: str) -> list[Path]:
    """Both figures into ``folder``; the estimator and noise of the base scenario where they are not axes."""
    if not rows:
        return []
    filled = [{**r, "_estimator": base["estimator"], "_pixel_noise": base["pixel_noise"]} for r in rows]
    return [
        plot_convergence_rate(filled, folder / "convergence_rate.png", title),
        plot_final_errors(filled, folder / "final_errors.png", title),
    ]
