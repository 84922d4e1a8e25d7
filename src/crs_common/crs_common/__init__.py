"""The project's shared core: one home for each concept that more than one package uses.

Pure layer (never imports rclpy): :mod:`crs_common.se3` (SE(3)/SO(3), ZYX Euler angles, theta-u),
:mod:`crs_common.validation` (input checks, array aliases), :mod:`crs_common.environment`.
ROS layer: :mod:`crs_common.ros` (message conversions, the node base; test-only harness in
:mod:`crs_common.ros.testing`).
"""
