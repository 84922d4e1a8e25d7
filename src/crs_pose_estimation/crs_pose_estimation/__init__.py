"""POSIT, refined POSIT, EPnP and EKF pose estimators, and the pose_estimator node."""
