# Fault matrix (issue 14), cell "occlusion": random per-point occlusion (probability per point and frame). Run: crs-pbvs sweep sweeps/fault_matrix/occlusion.yaml --out DIR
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
  faults.occlusion_probability: [0.2]
