"""Motion as data: Trajectory, trajectory files, keyframed gestures, capture import."""
