"""The 3D scene of a run for viewers: geometry (no rclpy), MarkerArray conversion, /tf for bags, the scene node."""
