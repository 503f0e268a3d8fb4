"""Gestures and emotions by name, prepare (style + check + repair), the feasibility matrix and
the evaluation on real captures."""

from styler.library.catalog import NEUTRAL, Library

__all__ = ["NEUTRAL", "Library"]
