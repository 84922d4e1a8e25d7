"""Repository-wide pytest set-up: every test run gets its own DDS domain, on this host only.

The variables are set before any test module imports rclpy, and child processes (the multi-process
tests) inherit them, so two test runs on one machine never see each other's participants.
"""

import os

from crs_common.environment import ensure_environment_prefix

# A domain from the process id, unless the caller chose one (0..101 are valid for Fast DDS on Linux).
os.environ["ROS_DOMAIN_ID"] = os.environ.get("CRS_TEST_DOMAIN_ID", str(1 + os.getpid() % 100))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
# Sweep workers take one ROS domain each: by default the 7 above the test domain (40 -> 43..49).
_test_domain = int(os.environ["ROS_DOMAIN_ID"])
os.environ.setdefault("CRS_SWEEP_DOMAIN_BASE", str(_test_domain + 3 if _test_domain + 10 <= 101 else _test_domain - 10))
os.environ.setdefault("CRS_SWEEP_DOMAIN_COUNT", "7")
# ament_index (message definitions for bags) needs the environment's prefix.
ensure_environment_prefix()
