"""Hardware side of styler: the arm's servo configuration, unit conversions, the bus and the
fake bus emulator."""
