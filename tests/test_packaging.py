"""What `pip install .` ships: every package of the source tree, and the data a clean install
needs (a wheel without styler.runtime or its page would still pass tests run from the tree)."""

from __future__ import annotations

import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def test_every_package_in_the_tree_is_installed():
    config = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(config["packages"])
    found = {".".join(p.parent.relative_to(REPO).parts)
             for root in ("styler", "hw") for p in (REPO / root).rglob("__init__.py")}
    assert found <= listed, f"not installed: {sorted(found - listed)}"


def test_the_studio_page_files_are_package_data():
    config = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    patterns = config["package-data"]["styler.runtime"]
    static = REPO / "styler" / "runtime"
    shipped = {p for pattern in patterns for p in static.glob(pattern)}
    assert shipped == set((static / "static").glob("*.*")) and shipped
