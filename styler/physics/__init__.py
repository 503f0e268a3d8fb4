"""Whether the arm can do a motion: the MuJoCo check and the servo simulation."""
