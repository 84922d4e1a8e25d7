"""CRS Catalyst-5T arm: DH kinematics, Jacobian, joint integration and the robot_sim node.

The modules ``kinematics`` and ``integrator`` never import rclpy.
"""
