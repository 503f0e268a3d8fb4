"""The `styler` command: a thin layer over the Python API (parse, call, print, exit status)."""

from styler.cli.main import main

__all__ = ["main"]
