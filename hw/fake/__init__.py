"""The fake bus: a Dynamixel Protocol 2.0 emulator of the arm's X-series servos on a pty."""
