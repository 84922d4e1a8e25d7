# The paper's servo experiment (section "PBVS simulation results"): the desired image is taken at
# desired_joint_positions, the arm starts at initial_joint_positions with the cube in view, and the
# controller servos with POSIT. Angles in radians, lengths in metres, times in seconds.
# Checked: the cube is fully in view from both configurations (0.52 m and 0.35 m away), both are
# inside the joint limits, and the Jacobian's condition number is 12.7 and 11.0.
initial_joint_positions: [0.24, 0.20, 1.47, -0.16, 0.54]
desired_joint_positions: [0.04, 0.68, 1.77, -0.05, 0.43]
object_pose: [-0.27, -0.01, 0.28, 0.0, 0.0, 0.0]   # T_base_object: x y z and ZYX Euler angles
hand_eye: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]           # T_tool0_camera, same form
estimator: posit
pixel_noise: 0.0
camera_rate: 30.0
control_rate: 100.0
gain: 0.5
duration: 20.0
seed: 0
faults:                                          # all off (crs_vision_sim.faults)
  outlier_probability: 0.0   # per point and frame
  outlier_px: 50.0           # size of an outlier's displacement, px
  drop_probability: 0.0      # per frame
  latency: 0.0               # s between the image time and the features' publication
  occlusion_probability: 0.0 # per point and frame
  focal_error: 0.0           # relative error of the estimator's focal length (0.02 = 2 %)
  principal_point_error: 0.0 # px
  hand_eye_error: [0, 0, 0, 0, 0, 0]  # configured minus true T_tool0_camera: x y z (m), ZYX (rad)
