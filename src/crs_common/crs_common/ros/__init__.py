"""The ROS 2 layer of the shared core: conversions between messages and arrays, the node base.

:mod:`crs_common.ros.testing` is for tests only; no library or node module imports it.

Importing it applies the project's Fast DDS profile (:mod:`crs_common.ros.fastdds`: a 100 ms heartbeat of reliable
writers) unless the user has one of their own.
"""

from crs_common.ros.fastdds import apply_project_profile

apply_project_profile()
