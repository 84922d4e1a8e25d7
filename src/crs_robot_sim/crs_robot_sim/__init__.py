"""CRS Catalyst-5T arm: DH kinematics, Jacobian, spatial transforms and the robot_sim node.

The modules ``kinematics``, ``transforms`` and ``validation`` never import rclpy.
"""
