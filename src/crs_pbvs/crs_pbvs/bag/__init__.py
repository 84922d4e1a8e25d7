"""rosbag2 MCAP bags: writing, reading, inspection, repair, recording, replay and re-estimation.

The plain modules (``msgdefs``, ``qos``, ``metadata``, ``writer``, ``reader``, ``info``, ``repair``,
``playback``) never import rclpy; ``recorder_node``, ``player`` and ``player_node`` are the ROS adapters.
The format is that of rosbag2 on Jazzy (DESIGN.md section 6): a folder with ``metadata.yaml``
(version 9) and ``<name>_0.mcap`` (profile ``ros2``, ``ros2msg`` schemas, ``cdr`` messages).
"""
