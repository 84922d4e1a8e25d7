# A sweep file for `crs-pbvs sweep` (README "Sweeps"): 2 estimators x 2 noise levels x 1 random start pose.
scenario:                 # the base scenario: these fields over the default one (or a path to a scenario file)
  duration: 15.0
seed: 0                   # seed of the random start poses
starts: 1                 # random initial joint configurations, cube kept in view
axes:                     # the grid is the product of these (the last varies fastest), times the starts
  estimator: [posit, ekf]
  pixel_noise: [0.0, 1.0]
