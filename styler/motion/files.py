"""Trajectory files: JSON or CSV (a versioned schema), and the atomic writes every file uses.

Trajectory JSON (`"format": "styler.trajectory"`, version 1):
    {"format": "styler.trajectory", "version": 1, "joints": [9 names],
     "times": [s, ...], "positions": [[rad x 9], ...],
     "boundaries": [s, ...] (optional), "metadata": {...} (optional)}
Trajectory CSV: header `time,<the 9 joint names>` (any column order), seconds and radians;
lines starting with `#` are comments.
The extension picks the format (.json, .csv; .bvh is read through styler.motion.mocap).
Transform files are styler.style.transform_file.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from styler.errors import InputError
from styler.motion.numbers import kind, not_a_number
from styler.motion.trajectory import Trajectory
from styler.robot.arm import JOINTS

__all__ = ["TRAJECTORY_FORMAT", "VERSION", "atomic_path", "check_log", "check_output",
           "file_mode", "read_document", "read_text", "read_trajectory", "required",
           "sha256_file", "trajectory_from_csv", "trajectory_from_dict", "trajectory_to_csv",
           "trajectory_to_dict", "write_atomic", "write_trajectory"]

TRAJECTORY_FORMAT = "styler.trajectory"
VERSION = 1
"""Version of the trajectory schema."""

def check_output(path: str | Path, option: str | None = None) -> Path:
    """Raise InputError naming `option` and the path as given unless a file can be written at
    `path` (not a folder, in a folder that exists and takes a new file: tried, as root passes
    any permission bits); for commands to check before their work, not after it."""
    p = Path(path)
    where = {"source": option, "field": str(path)} if option else {"source": str(path)}
    if not str(path).strip():
        raise InputError("is empty: name a file", source=option or "output")
    if p.is_dir():
        raise InputError("is a folder, not a file", **where)
    if not p.parent.exists():
        raise InputError(f"folder {p.parent} does not exist", **where)
    if not p.parent.is_dir():
        raise InputError(f"{p.parent} is not a folder", **where)
    try:
        fd, probe = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    except OSError as e:
        raise InputError(f"cannot write in {p.parent}: {(e.strerror or str(e)).lower()}",
                         **where) from None
    os.close(fd)
    os.unlink(probe)
    return p


def check_log(path: str | Path, option: str = "--log") -> Path:
    """`check_output` for a log that is written line by line as it runs: a file already there
    is overwritten only if it is a log (JSON lines of objects, not a styler document), so a
    mistyped `--log` does not destroy a trajectory or another file."""
    p = check_output(path, option)
    if p.is_file() and p.stat().st_size:
        with open(p, "rb") as f:
            first = f.readline(65536)
        try:
            line = json.loads(first)
            log = isinstance(line, dict) and "format" not in line
        except ValueError:
            log = False
        if not log:
            raise InputError("exists and is not a log: not overwritten (remove it, or name "
                             "another file)", source=option, field=str(path))
    return p


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str = ".tmp") -> Iterator[Path]:
    """A temporary file beside `path` for the block to write, renamed onto `path` when it ends
    well and removed when not: a failure leaves the previous file (or none), never half of one.
    An OSError names `path`, not the temporary file the user never gave."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    except OSError as e:
        raise OSError(e.errno, e.strerror, str(path)) from None
    os.close(fd)
    tmp = Path(name)
    try:
        os.chmod(tmp, file_mode())  # mkstemp makes it private; a written file is not
        yield tmp
        os.replace(tmp, path)
    except OSError as e:
        raise OSError(e.errno, e.strerror, str(path)) from None
    finally:
        tmp.unlink(missing_ok=True)


def write_atomic(path: str | Path, write: Callable[[io.TextIOBase], None] | str) -> Path:
    """Write text to `path` through a temporary file in the same folder, then rename."""
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="") as f:
        if isinstance(write, str):
            f.write(write)
        else:
            write(f)
    return path


def file_mode() -> int:
    """The permissions a newly created file gets here (0o666 less the umask)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def sha256_file(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes (provenance of learned transforms)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def read_text(path: Path) -> str:
    """The UTF-8 text of an input file, or InputError naming it (missing, unreadable, binary)."""
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError("file not found", source=str(path)) from None
    except OSError as e:
        raise InputError(f"cannot read: {e.strerror or e}", source=str(path)) from None
    except UnicodeDecodeError as e:
        raise InputError(f"not a UTF-8 text file (byte {e.start})", source=str(path)) from None


def read_document(path: Path, expected: str, versions: tuple[int, ...] = (VERSION,)
                  ) -> dict[str, Any]:
    """A versioned JSON document of format `expected`, or InputError naming the file."""
    text = read_text(path)
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(f"not valid JSON ({e})", source=str(path)) from None
    if not isinstance(doc, dict) or doc.get("format") != expected:
        raise InputError(f"not a {expected} file (\"format\" should be {expected!r})",
                         source=str(path), field="format")
    if doc.get("version") not in versions:
        raise InputError(f"unsupported version {doc.get('version')!r} (this styler reads "
                         f"{', '.join(map(str, versions))})", source=str(path), field="version")
    return doc


def required(doc: dict[str, Any], key: str, source: str) -> Any:
    """doc[key], or InputError naming the missing field."""
    if key not in doc:
        raise InputError("missing", source=source, field=key)
    return doc[key]


# --- trajectories -------------------------------------------------------------------------


def trajectory_to_dict(traj: Trajectory) -> dict[str, Any]:
    """The JSON document of a trajectory."""
    doc: dict[str, Any] = {
        "format": TRAJECTORY_FORMAT,
        "version": VERSION,
        "joints": list(JOINTS),
        "times": [round(float(t), 9) for t in traj.times],
        "positions": [[round(float(v), 9) for v in row] for row in traj.positions],
    }
    if traj.boundaries:
        doc["boundaries"] = [round(b, 9) for b in traj.boundaries]
    if traj.metadata:
        doc["metadata"] = dict(traj.metadata)
    return doc


def trajectory_from_dict(doc: dict[str, Any], source: str = "") -> Trajectory:
    """A trajectory from its JSON document; columns are reordered to the model's joint order."""
    joints = required(doc, "joints", source)
    if not isinstance(joints, list) or not all(isinstance(j, str) for j in joints):
        raise InputError("must be a list of joint names", source=source, field="joints")
    _check_names(joints, source, "joints")
    raw = {k: required(doc, k, source) for k in ("times", "positions")}
    arrays = {}
    for key, value in raw.items():
        if isinstance(value, list) and (bad := not_a_number(value)) is not None:
            raise InputError(f"{bad} is not a number", source=source, field=key)
        try:
            arrays[key] = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            rows = "numbers" if key == "times" else "rows of numbers, all as long"
            raise InputError(f"must be {rows}", source=source, field=key) from None
    times, positions = arrays["times"], arrays["positions"]
    if positions.ndim != 2 or positions.shape[1] != len(joints):
        raise InputError(f"each row must have {len(joints)} values, one per joint",
                         source=source, field="positions")
    positions = _in_model_order(joints, positions)  # the names were checked above
    try:
        metadata = doc.get("metadata")
        return Trajectory(times, positions, boundaries=doc.get("boundaries"),
                          metadata={} if metadata is None else metadata)
    except InputError as e:
        raise e.at(source) from None


def _reorder(names: list[str], values: np.ndarray, source: str, field: str) -> np.ndarray:
    _check_names(names, source, field)
    return _in_model_order(names, values)


def _in_model_order(names: list[str], values: np.ndarray) -> np.ndarray:
    """The columns of `values`, named `names` (checked), in the model's joint order."""
    return values[:, [names.index(j) for j in JOINTS]]


def _check_names(names: list[str], source: str, field: str) -> None:
    """Every joint of the model, once, and no other name."""
    missing = [j for j in JOINTS if j not in names]
    unknown = [j for j in names if j not in JOINTS]
    if unknown:
        raise InputError(f"unknown joint {unknown[0]!r} (joints: {', '.join(JOINTS)})",
                         source=source, field=field)
    if missing:
        raise InputError(f"missing joint {missing[0]!r}", source=source, field=field)
    if len(set(names)) != len(names):
        raise InputError("a joint appears twice", source=source, field=field)


def trajectory_to_csv(traj: Trajectory, f: io.TextIOBase) -> None:
    """Write `time,<joints>` rows (seconds, radians)."""
    w = csv.writer(f, lineterminator="\n")
    w.writerow(["time", *JOINTS])
    for t, row in zip(traj.times, traj.positions, strict=True):
        w.writerow([f"{t:.9g}", *(f"{v:.9g}" for v in row)])


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def trajectory_from_csv(text: str, source: str = "") -> Trajectory:
    """A trajectory from CSV text with header `time,<the 9 joint names>`."""
    text = text.removeprefix("\ufeff")  # a byte-order mark, as spreadsheets write
    numbered = [(k, ln) for k, ln in enumerate(text.splitlines(), start=1)
                if ln.strip() and not ln.lstrip().startswith("#")]
    if not numbered:
        raise InputError("empty file", source=source)
    rows = list(csv.reader(ln for _, ln in numbered))
    header = [h.strip() for h in rows[0]]
    if not header or header[0] != "time":
        raise InputError("first column must be 'time'", source=source, field="header")
    values = []
    for (line, _), row in zip(numbered[1:], rows[1:], strict=True):
        if len(row) != len(header):  # a short last row: the file was cut off
            raise InputError(f"line {line}: {len(row)} values, the header has {len(header)}",
                             source=source)
        try:
            values.append([float(v) for v in row])
        except ValueError:
            k, v = next((k, v) for k, v in enumerate(row) if not _is_number(v))
            raise InputError(f"line {line}, column {header[k]!r}: {v.strip()!r} is not a "
                             "number", source=source) from None
    data = np.array(values, dtype=float).reshape(len(values), len(header))
    positions = _reorder(header[1:], data[:, 1:], source, "header")
    try:
        return Trajectory(data[:, 0], positions)
    except InputError as e:
        raise e.at(source) from None


def _path(path: Any, what: str) -> Path:
    if not isinstance(path, str | os.PathLike):
        raise InputError(f"must be a file path, not {kind(path)}", field=what)
    return Path(path)


def read_trajectory(path: str | Path, side: str = "right") -> Trajectory:
    """Read a trajectory from .json, .csv or .bvh (retargeted onto the arm)."""
    path = _path(path, "path")
    suffix = path.suffix.lower()
    if not path.exists():
        raise InputError("file not found", source=str(path))
    if suffix == ".bvh":
        from styler.motion.mocap import import_bvh

        return import_bvh(path, side=side)
    if suffix == ".json":
        traj = trajectory_from_dict(read_document(path, TRAJECTORY_FORMAT), str(path))
    elif suffix == ".csv":
        traj = trajectory_from_csv(read_text(path), str(path))
    else:
        raise InputError(f"unknown extension {suffix!r}; use .json, .csv or .bvh",
                         source=str(path))
    return traj.replace(metadata={"source": path.name, **traj.metadata})


def write_trajectory(traj: Trajectory, path: str | Path) -> Path:
    """Write a trajectory; the extension (.json or .csv) picks the format."""
    if not isinstance(traj, Trajectory):
        raise InputError(f"must be a Trajectory, not {type(traj).__name__}", field="traj")
    path = _path(path, "path")
    suffix = path.suffix.lower()
    if suffix == ".json":
        return write_atomic(path, json.dumps(trajectory_to_dict(traj), indent=1) + "\n")
    if suffix == ".csv":
        return write_atomic(path, lambda f: trajectory_to_csv(traj, f))
    raise InputError(f"unknown extension {suffix!r}; use .json or .csv", source=str(path))
