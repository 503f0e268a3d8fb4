"""The arm: joint names and categories, kinematics from models/arm9.xml, the servo registry."""
