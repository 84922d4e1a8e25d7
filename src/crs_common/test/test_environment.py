"""The environment's prefix on AMENT_PREFIX_PATH: added once, the user's entries kept, and enough for the bags."""

import os
import subprocess
import sys

from crs_common.environment import with_environment_prefix


def test_prefix_is_added_first_once_and_user_entries_are_kept():
    env = {"AMENT_PREFIX_PATH": "/opt/ros/jazzy"}
    with_environment_prefix(env)
    assert env["AMENT_PREFIX_PATH"].split(os.pathsep) == [sys.prefix, "/opt/ros/jazzy"]
    with_environment_prefix(env)
    assert env["AMENT_PREFIX_PATH"].split(os.pathsep) == [sys.prefix, "/opt/ros/jazzy"]
    empty: dict[str, str] = {}
    assert with_environment_prefix(empty)["AMENT_PREFIX_PATH"] == sys.prefix


def test_message_definitions_are_found_without_ament_prefix_path_set():
    env = {k: v for k, v in os.environ.items() if k != "AMENT_PREFIX_PATH"}
    code = "from crs_pbvs.bag.msgdefs import definition_text; print(definition_text('sensor_msgs/msg/JointState'))"
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "MSG: std_msgs/Header" in done.stdout
