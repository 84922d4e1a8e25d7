# Fault matrix (issue 14), cell "hand_eye": hand-eye error, configured minus true T_tool0_camera (2 mm along x, 0.5 deg about z). Run: crs-pbvs sweep sweeps/fault_matrix/hand_eye.yaml --out DIR
# or all cells: make fault-matrix (scripts/fault_matrix.py; the same cases on the ROS-free loop).
scenario:                 # a faster, shorter servo than the default one
  gain: 1.0
  duration: 10.0
  pixel_noise: 1.0
seed: 0                   # the same 3 random start poses in every file
starts: 3
start_spread: 0.25
axes:
  estimator: [posit, epnp, posit_ransac, ekf]
  faults.hand_eye_error: [[0.002, 0.0, 0.0, 0.00873, 0.0, 0.0]]
