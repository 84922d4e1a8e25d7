# The fault matrix (issue 14): estimator x fault x level x random starts, run by scripts/fault_matrix.py
# (make fault-matrix). Small on purpose (a shared 2-core machine): 4 estimators x 5 cells x 3 starts = 60 short runs.
base:                     # scenario fields over the default scenario (a faster, shorter servo)
  gain: 1.0
  duration: 10.0
  pixel_noise: 1.0
estimators: [posit, epnp, posit_ransac, ekf]
starts: 3                 # random initial configurations (crs_pbvs.experiment.sweep.draw_cases), the same for every cell
spread: 0.25              # rad, half-width of the box around the desired joints the starts are drawn from
seed: 0
cells:                    # name: the scenario's faults block for that cell (names of crs_vision_sim.faults)
  none: {}
  outliers_5pct_50px: {outlier_probability: 0.05, outlier_px: 50.0}
  drop_30pct: {drop_probability: 0.30}
  latency_0.1s: {latency: 0.1}
  focal_2pct: {focal_error: 0.02}
