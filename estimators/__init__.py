"""State estimation on the ground plane: motion and measurement models, EKF, fixed-lag smoother."""
