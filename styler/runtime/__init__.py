"""Playing checked motions on a backend (MuJoCo or the servos)."""
