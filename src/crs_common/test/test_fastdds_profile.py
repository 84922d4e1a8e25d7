"""The project's Fast DDS profile: applied on import of ``crs_common.ros`` when the user has none, read by Fast DDS
itself without a parse error (a corrupted copy makes Fast DDS report one: the check can fail), and never in place of
a user's own profile."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from crs_common.ros import fastdds

PROBE = """
import os, rclpy
from std_msgs.msg import String
import crs_common.ros  # applies the profile
from crs_common.ros.fastdds import PROFILES_ENV
rclpy.init()
node = rclpy.create_node("fastdds_profile_probe")
node.create_publisher(String, "/fastdds_profile_probe", 10).publish(String(data="x"))
print("profile:", os.environ.get(PROFILES_ENV))
node.destroy_node()
rclpy.shutdown()
"""


def run_probe(tmp_path: Path, profiles_file: str | None) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != fastdds.PROFILES_ENV}
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if profiles_file is not None:
        env[fastdds.PROFILES_ENV] = profiles_file
    return subprocess.run(
        [sys.executable, "-c", PROBE], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120
    )


@pytest.mark.ros
def test_the_project_profile_is_applied_and_parsed_by_fast_dds(tmp_path: Path) -> None:
    done = run_probe(tmp_path, None)
    assert done.returncode == 0, done.stderr
    assert f"profile: {fastdds.PROFILE}" in done.stdout
    assert "XMLPARSER" not in done.stdout + done.stderr, done.stdout  # Fast DDS logs to stdout
    # the negative control: Fast DDS does read the file and reports a broken one
    broken = tmp_path / "broken.xml"
    broken.write_text(fastdds.PROFILE.read_text().replace("heartbeatPeriod>", "heartbeatPeriodTypo>"))
    done = run_probe(tmp_path, str(broken))
    assert done.returncode == 0, done.stderr
    assert "XMLPARSER" in done.stdout and "heartbeatPeriodTypo" in done.stdout


def test_the_profile_sets_a_100_ms_heartbeat_for_every_writer() -> None:
    text = fastdds.PROFILE.read_text()
    assert 'is_default_profile="true"' in text and "<data_writer" in text
    assert "<sec>0</sec>" in text and "<nanosec>100000000</nanosec>" in text


def test_a_users_profile_is_kept(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(fastdds.PROFILES_ENV, "/their/profile.xml")
    assert fastdds.apply_project_profile() == Path("/their/profile.xml")
    assert os.environ[fastdds.PROFILES_ENV] == "/their/profile.xml"
    monkeypatch.delenv(fastdds.PROFILES_ENV)
    monkeypatch.chdir(tmp_path)
    (tmp_path / fastdds.WORKING_DIRECTORY_PROFILES).write_text("<profiles/>")
    assert fastdds.apply_project_profile() == (tmp_path / fastdds.WORKING_DIRECTORY_PROFILES).resolve()
    assert fastdds.PROFILES_ENV not in os.environ  # Fast DDS loads the working directory's file itself
    monkeypatch.chdir(tmp_path.parent)
    assert fastdds.apply_project_profile() == fastdds.PROFILE
    assert os.environ[fastdds.PROFILES_ENV] == str(fastdds.PROFILE)
