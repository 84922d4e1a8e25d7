"""Camera and object model of the simulator, and the vision_sim node.

The modules ``camera`` and ``object_model`` never import rclpy.
"""
