"""Console-script entry points of every executable, light enough that a signal during start-up is clean.

A console script imports its target module before it calls anything, and the node modules import rclpy,
NumPy, SciPy and OpenCV: several seconds on a loaded machine, during which Python's default SIGINT
handler would turn a Ctrl-C into a ``KeyboardInterrupt`` traceback. So every console script points here.
This module imports only the standard library; :func:`launch` installs handlers that end the process at
once with exit code 128 + the signal number (130 for SIGINT, 143 for SIGTERM; nothing to clean up yet, no
traceback), then imports the node module and calls its ``main()``, whose ``run_node`` replaces them with
the orderly shutdown path (exit 0; ``crs_common.ros.node``).

That leaves the interpreter's own start-up before the console script's first line: Python installs its
SIGINT handler before it imports ``site``, whose processing of the venv's ``.pth`` files (one of them
re-executes the interpreter: ``ros_wheels_bootstrapper``) takes 50-250 ms, and a Ctrl-C in there ends in
"Fatal Python error: init_import_site" with a ``KeyboardInterrupt`` traceback (exit 1). ``make venv``
therefore replaces pip's console scripts of :data:`EXECUTABLES` by :func:`write_console_scripts`'s: run
with ``python -S``, they install the handlers above as their first statements, then import ``site``. What
is left is the interpreter's initialisation before a script's first line (no imports; a few ms): a signal
there ends the process by its default action (killed by SIGINT/SIGTERM, which a shell reports as 130/143),
silently.

A new executable: one line in :data:`EXECUTABLES`, one function below, and in its package's setup.py
``"<name> = crs_common.ros.entry_points:<name>"``. Only names are listed here, nothing is imported until
the executable runs, so the table adds no dependency between the packages.
"""

from __future__ import annotations

import importlib
import os
import signal
import sys
from pathlib import Path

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


#: The console script :func:`write_console_scripts` writes (``python -S``: the handlers before ``site``).
CONSOLE_SCRIPT = """#!{interpreter}
# Written by `python -m crs_common.ros.entry_points {bin_dir}` (make venv) over pip's console script: the
# start-up handlers come before `site` and the .pth files (see crs_common/ros/entry_points.py). `_signal`
# and `posix` are built into the interpreter (`signal` and `os` would import enum, functools, ...).
import _signal
import posix


def _exit_at_once(signum, frame):
    posix._exit(128 + signum)


_signal.signal(2, _exit_at_once)  # SIGINT
_signal.signal(15, _exit_at_once)  # SIGTERM
# Blocked (kept pending) through `site`, whose ros_wheels_bootstrapper may re-execute this script: the
# blocked mask survives the exec, the handlers would not.
_signal.pthread_sigmask(_signal.SIG_BLOCK, {{2, 15}})
import site  # noqa: E402

site.main()
_signal.pthread_sigmask(_signal.SIG_UNBLOCK, {{2, 15}})  # a signal that came meanwhile: 128 + signal now
from crs_common.ros.entry_points import launch  # noqa: E402

raise SystemExit(launch({name!r}))
"""

#: GNU env (coreutils >= 8.31) starts the interpreter with SIGINT and SIGTERM blocked (pending, not lost).
ENV_BLOCKING = ("/usr/bin/env", "-S", "--block-signal=INT,TERM")


def _env_blocks_signals() -> bool:
    import subprocess

    try:
        return subprocess.run([*ENV_BLOCKING[::2], "true"], capture_output=True, timeout=10).returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False


def write_console_scripts(bin_dir: str | Path, python: str | None = None) -> list[Path]:
    """Write the console script of every executable of :data:`EXECUTABLES` found in ``bin_dir`` anew.

    Their interpreter line is ``python -S``, behind ``env --block-signal=INT,TERM`` where GNU env has it.
    """
    bin_dir = Path(bin_dir)
    interpreter = f"{python or sys.executable} -S"
    if _env_blocks_signals():
        interpreter = " ".join([*ENV_BLOCKING, interpreter])
    written = []
    for name in EXECUTABLES:
        path = bin_dir / name
        if path.exists():
            path.write_text(CONSOLE_SCRIPT.format(interpreter=interpreter, bin_dir=bin_dir, name=name))
            path.chmod(0o755)
            written.append(path)
    return written


if __name__ == "__main__":
    if len(sys.argv) != 2:
        raise SystemExit(f"usage: python -m crs_common.ros.entry_points BIN_DIR (got {sys.argv[1:]})")
    print(f"console scripts written: {', '.join(p.name for p in write_console_scripts(sys.argv[1]))}")
