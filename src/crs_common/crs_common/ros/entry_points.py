"""Console-script entry points of every executable, light enough that a signal during start-up is clean.

A console script imports its target module before it calls anything, and the node modules import rclpy,
NumPy, SciPy and OpenCV: several seconds on a loaded machine, during which Python's default SIGINT
handler would turn a Ctrl-C into a ``KeyboardInterrupt`` traceback. So every console script points here.
This module imports only the standard library; :func:`launch` installs handlers that end the process at
once with exit code 128 + the signal number (130 for SIGINT, 143 for SIGTERM; nothing to clean up yet, no
traceback), then imports the node module and calls its ``main()``, whose ``run_node`` replaces them with
the orderly shutdown path (exit 0; ``crs_common.ros.node``).

A new executable: one line in :data:`EXECUTABLES`, one function below, and in its package's setup.py
``"<name> = crs_common.ros.entry_points:<name>"``. Only names are listed here, nothing is imported until
the executable runs, so the table adds no dependency between the packages.
"""

from __future__ import annotations

import importlib
import os
import signal

#: Executable name -> ``module:function`` of its ``main()``.
EXECUTABLES = {
    "robot_sim_node": "crs_robot_sim.robot_sim_node:main",
    "vision_sim_node": "crs_vision_sim.vision_sim_node:main",
    "pose_estimator_node": "crs_pose_estimation.pose_estimator_node:main",
    "pbvs_controller_node": "crs_pbvs.controller_node:main",
    "bag_recorder_node": "crs_pbvs.bag.recorder_node:main",
    "bag_player_node": "crs_pbvs.bag.player_node:main",
    "scene_node": "crs_pbvs.scene.scene_node:main",
    "foxglove_bridge_node": "crs_pbvs.live.bridge_node:main",
}


def _exit_at_once(signum: int, frame: object) -> None:
    os._exit(128 + signum)


def launch(name: str) -> int:
    """Run executable ``name`` of :data:`EXECUTABLES`; a signal before its ``main()`` runs exits 128 + signal."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _exit_at_once)
    module, _, function = EXECUTABLES[name].partition(":")
    return int(getattr(importlib.import_module(module), function)())


def robot_sim_node() -> int:
    return launch("robot_sim_node")


def vision_sim_node() -> int:
    return launch("vision_sim_node")


def pose_estimator_node() -> int:
    return launch("pose_estimator_node")


def pbvs_controller_node() -> int:
    return launch("pbvs_controller_node")


def bag_recorder_node() -> int:
    return launch("bag_recorder_node")


def bag_player_node() -> int:
    return launch("bag_player_node")


def scene_node() -> int:
    return launch("scene_node")


def foxglove_bridge_node() -> int:
    return launch("foxglove_bridge_node")
