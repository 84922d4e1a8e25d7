"""The ROS 2 layer of the shared core: conversions between messages and arrays, the node base.

:mod:`crs_common.ros.testing` is for tests only; no library or node module imports it.
"""
