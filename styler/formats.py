"""Files: trajectories as JSON or CSV, transforms as JSON (versioned schemas), atomic writes.

Trajectory JSON (`"format": "styler.trajectory"`, version 1):
    {"format": "styler.trajectory", "version": 1, "joints": [9 names],
     "times": [s, ...], "positions": [[rad x 9], ...],
     "boundaries": [s, ...] (optional), "metadata": {...} (optional)}
Trajectory CSV: header `time,<the 9 joint names>` (any column order), seconds and radians;
lines starting with `#` are comments.
Transform JSON (`"format": "styler.transform"`, version 2; version 1, without the components
beyond the paper, is still read): see `transform_to_dict`.
The extension picks the format (.json, .csv; .bvh is read through styler.mocap).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from styler.arm import CATEGORIES, JOINTS
from styler.errors import InputError
from styler.gating import Descriptor
from styler.periods import Segmentation
from styler.speed import SpeedTemplate
from styler.trajectory import Trajectory
from styler.transform import Components, LearnSettings, Provenance, Source, Transform

TRAJECTORY_FORMAT = "styler.trajectory"
TRANSFORM_FORMAT = "styler.transform"
VERSION = 1
"""Version of the trajectory schema."""

TRANSFORM_VERSION = 2
"""Version of the transform schema written; TRANSFORM_READS lists those read."""

TRANSFORM_READS = (1, 2)


def write_atomic(path: str | Path, write: Callable[[io.TextIOBase], None] | str) -> Path:
    """Write text to `path` through a temporary file in the same folder, then rename.

    A failure leaves the previous file (or no file) in place, never a half-written one.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.chmod(tmp, file_mode())  # mkstemp makes it private; a written file is not
        with os.fdopen(fd, "w", newline="") as f:
            if isinstance(write, str):
                f.write(write)
            else:
                write(f)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def file_mode() -> int:
    """The permissions a newly created file gets here (0o666 less the umask)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def sha256_file(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes (provenance of learned transforms)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _read_json(path: Path, expected: str, versions: tuple[int, ...] = (VERSION,)) -> dict[str, Any]:
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError("file not found", source=str(path)) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise InputError(f"not valid JSON ({e})", source=str(path)) from None
    if not isinstance(doc, dict) or doc.get("format") != expected:
        raise InputError(f"not a {expected} file (\"format\" should be {expected!r})",
                         source=str(path), field="format")
    if doc.get("version") not in versions:
        raise InputError(f"unsupported version {doc.get('version')!r} (this styler reads "
                         f"{', '.join(map(str, versions))})", source=str(path), field="version")
    return doc


def _field(doc: dict[str, Any], key: str, source: str) -> Any:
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
    joints = _field(doc, "joints", source)
    try:
        positions = np.asarray(_field(doc, "positions", source), dtype=float)
        times = np.asarray(_field(doc, "times", source), dtype=float)
    except (TypeError, ValueError):
        raise InputError("times and positions must be numbers", source=source,
                         field="positions") from None
    if positions.ndim != 2 or positions.shape[1] != len(joints):
        raise InputError(f"each row must have {len(joints)} values, one per joint",
                         source=source, field="positions")
    positions = _reorder(list(joints), positions, source, "joints")
    try:
        return Trajectory(times, positions, boundaries=doc.get("boundaries"),
                          metadata=doc.get("metadata") or {})
    except InputError as e:
        raise e.at(source) from None


def _reorder(names: list[str], values: np.ndarray, source: str, field: str) -> np.ndarray:
    missing = [j for j in JOINTS if j not in names]
    unknown = [j for j in names if j not in JOINTS]
    if unknown:
        raise InputError(f"unknown joint {unknown[0]!r} (joints: {', '.join(JOINTS)})",
                         source=source, field=field)
    if missing:
        raise InputError(f"missing joint {missing[0]!r}", source=source, field=field)
    if len(set(names)) != len(names):
        raise InputError("a joint appears twice", source=source, field=field)
    return values[:, [names.index(j) for j in JOINTS]]


def trajectory_to_csv(traj: Trajectory, f: io.TextIOBase) -> None:
    """Write `time,<joints>` rows (seconds, radians)."""
    w = csv.writer(f, lineterminator="\n")
    w.writerow(["time", *JOINTS])
    for t, row in zip(traj.times, traj.positions, strict=True):
        w.writerow([f"{t:.9g}", *(f"{v:.9g}" for v in row)])


def trajectory_from_csv(text: str, source: str = "") -> Trajectory:
    """A trajectory from CSV text with header `time,<the 9 joint names>`."""
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise InputError("empty file", source=source)
    rows = list(csv.reader(lines))
    header = [h.strip() for h in rows[0]]
    if not header or header[0] != "time":
        raise InputError("first column must be 'time'", source=source, field="header")
    try:
        data = np.array([[float(v) for v in r] for r in rows[1:]], dtype=float)
    except ValueError as e:
        line = next(i for i, r in enumerate(rows[1:], start=2) if not _numeric(r))
        raise InputError(f"line {line}: {e}", source=source) from None
    if data.ndim != 2 or data.shape[1] != len(header):
        raise InputError(f"every row needs {len(header)} values", source=source)
    positions = _reorder(header[1:], data[:, 1:], source, "header")
    try:
        return Trajectory(data[:, 0], positions)
    except InputError as e:
        raise e.at(source) from None


def _numeric(row: list[str]) -> bool:
    try:
        [float(v) for v in row]
    except ValueError:
        return False
    return True


def read_trajectory(path: str | Path, side: str = "right") -> Trajectory:
    """Read a trajectory from .json, .csv or .bvh (retargeted onto the arm)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if not path.exists():
        raise InputError("file not found", source=str(path))
    if suffix == ".bvh":
        from styler.mocap import import_bvh

        return import_bvh(path, side=side)
    if suffix == ".json":
        traj = trajectory_from_dict(_read_json(path, TRAJECTORY_FORMAT), str(path))
    elif suffix == ".csv":
        traj = trajectory_from_csv(path.read_text(), str(path))
    else:
        raise InputError(f"unknown extension {suffix!r}; use .json, .csv or .bvh",
                         source=str(path))
    return traj.replace(metadata={"source": path.name, **traj.metadata})


def write_trajectory(traj: Trajectory, path: str | Path) -> Path:
    """Write a trajectory; the extension (.json or .csv) picks the format."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".json":
        return write_atomic(path, json.dumps(trajectory_to_dict(traj), indent=1) + "\n")
    if suffix == ".csv":
        return write_atomic(path, lambda f: trajectory_to_csv(traj, f))
    raise InputError(f"unknown extension {suffix!r}; use .json or .csv", source=str(path))


# --- transforms ---------------------------------------------------------------------------


def _template_dict(t: SpeedTemplate) -> dict[str, Any]:
    return {"rate": t.rate, "path_length": round(t.path_length, 9),
            "duration": round(t.duration, 9), "rho": [round(float(v), 6) for v in t.rho]}


def _rounded(values: dict[str, float] | np.ndarray, names: tuple[str, ...] = JOINTS
             ) -> dict[str, float]:
    items = values.items() if isinstance(values, dict) else zip(names, values, strict=True)
    return {k: round(float(v), 9) for k, v in items}


def _components_dict(c: Components, source: str) -> dict[str, Any]:
    return {
        "tempo": {"ratio": round(c.tempo, 9), "source": source},
        "holds": {"move_ratio": round(c.move_ratio, 9), "hold_ratio": round(c.hold_ratio, 9)},
        "posture": _rounded(c.posture),
        "reach": _rounded(c.reach),
        "phase": _rounded(c.phase),
        "texture": {"speed_ratio": round(c.speed_ratio, 9)},
        "gating": {"mean": _rounded(c.source.mean), "spread": _rounded(c.source.spread)},
    }


def transform_to_dict(t: Transform) -> dict[str, Any]:
    """The JSON document of a transform: templates, amplitudes, the components beyond the
    paper (when learned), settings and provenance."""
    seg = t.settings.segmentation
    extra = ({"components": _components_dict(t.components, t.settings.tempo_source)}
             if t.components is not None else {})
    return {
        "format": TRANSFORM_FORMAT,
        "version": TRANSFORM_VERSION if t.components is not None else 1,
        "name": t.name,
        "description": t.description,
        "speed": {
            "template_period": t.settings.template_period,
            "neutral": _template_dict(t.speed_neutral),
            "emotional": _template_dict(t.speed_emotional),
            "duration_ratio": round(t.duration_ratio, 9),
        },
        "amplitude": {
            "source": t.settings.amplitude_source,
            "neutral": {c: round(v, 9) for c, v in t.amplitude_neutral.items()},
            "emotional": {c: round(v, 9) for c, v in t.amplitude_emotional.items()},
            "ratio": {c: round(v, 9) for c, v in t.amplitude_ratio.items()},
        },
        **extra,
        "settings": {"segmentation": {"mode": seg.mode, "smoothing": seg.smoothing,
                                      "min_period": seg.min_period,
                                      "depth": seg.depth, "floor": seg.floor,
                                      "joint": seg.joint}},
        "provenance": {
            "sources": [{"role": s.role, "file": s.file, "sha256": s.sha256}
                        for s in t.provenance.sources],
            "styler_version": t.provenance.styler_version,
            "attribution": t.provenance.attribution,
            "license": t.provenance.license,
            "command": t.provenance.command,
        },
    }


def _template(doc: Any, source: str, field: str) -> SpeedTemplate:
    try:
        rho = np.asarray(doc["rho"], dtype=float)
        rate, length = float(doc["rate"]), float(doc["path_length"])
    except (KeyError, TypeError, ValueError):
        raise InputError("needs rho (numbers), rate and path_length", source=source,
                         field=field) from None
    if rho.ndim != 1 or len(rho) < 2 or not np.all(np.isfinite(rho)) or np.any(rho <= 0):
        raise InputError("rho must be a list of positive numbers", source=source, field=field)
    if not (rate > 0 and length >= 0):
        raise InputError("rate must be > 0 and path_length >= 0", source=source, field=field)
    if len(rho) != 100:
        from styler.speed import BINS

        centres = (np.arange(BINS) + 0.5) / BINS
        rho = np.interp(centres, (np.arange(len(rho)) + 0.5) / len(rho), rho)
    return SpeedTemplate(rho, rate, length)


def _amplitudes(doc: Any, source: str, field: str) -> dict[str, float]:
    if not isinstance(doc, dict):
        raise InputError("must map categories to numbers", source=source, field=field)
    out = {}
    for c in CATEGORIES:
        v = doc.get(c)
        if not isinstance(v, int | float) or not np.isfinite(v) or v < 0:
            raise InputError(f"{c} must be a number >= 0", source=source, field=field)
        out[c] = float(v)
    return out


def _numbers(doc: Any, names: tuple[str, ...], source: str, field: str,
             positive: bool = False) -> np.ndarray:
    """Finite numbers for each name of a mapping (positive ones if asked)."""
    if not isinstance(doc, dict):
        raise InputError(f"must map {', '.join(names[:2])}, ... to numbers", source=source,
                         field=field)
    out = []
    for k in names:
        v = doc.get(k)
        if not isinstance(v, int | float) or not np.isfinite(v) or (positive and v <= 0):
            raise InputError(f"{k} must be a {'positive ' if positive else ''}number",
                             source=source, field=field)
        out.append(float(v))
    return np.array(out)


def _components(doc: Any, source: str) -> Components:
    if not isinstance(doc, dict):
        raise InputError("must be an object", source=source, field="components")

    def part(key: str) -> Any:
        return _field(doc, key, source)

    def one(key: str, item: str) -> float:
        return float(_numbers(part(key), (item,), source, f"components.{key}", True)[0])

    cats = tuple(CATEGORIES)
    gate = part("gating")
    return Components(
        tempo=one("tempo", "ratio"),
        move_ratio=one("holds", "move_ratio"),
        hold_ratio=one("holds", "hold_ratio"),
        posture=_numbers(part("posture"), JOINTS, source, "components.posture"),
        reach=dict(zip(cats, _numbers(part("reach"), cats, source, "components.reach", True),
                       strict=True)),
        phase=dict(zip(cats, _numbers(part("phase"), cats, source, "components.phase"),
                       strict=True)),
        speed_ratio=one("texture", "speed_ratio"),
        source=Descriptor(
            _numbers(gate.get("mean") if isinstance(gate, dict) else None, JOINTS, source,
                     "components.gating.mean"),
            _numbers(gate.get("spread") if isinstance(gate, dict) else None, JOINTS, source,
                     "components.gating.spread")),
    )


def transform_from_dict(doc: dict[str, Any], source: str = "") -> Transform:
    """A transform from its JSON document, validated."""
    sp, amp = _field(doc, "speed", source), _field(doc, "amplitude", source)
    settings_doc = doc.get("settings", {}).get("segmentation", {})
    comp_doc = doc.get("components")
    try:
        seg = Segmentation(**settings_doc)
        tempo_source = comp_doc.get("tempo", {}).get("source", "both") \
            if isinstance(comp_doc, dict) and isinstance(comp_doc.get("tempo"), dict) else "both"
        settings = LearnSettings(seg, amp.get("source", "mean"),
                                 sp.get("template_period", "longest"), tempo_source)
    except TypeError as e:
        raise InputError(str(e), source=source, field="settings") from None
    except InputError as e:
        raise e.at(source) from None
    prov = doc.get("provenance", {})
    sources = tuple(Source(s.get("role", ""), s.get("file", ""), s.get("sha256", ""))
                    for s in prov.get("sources", []))
    return Transform(
        name=str(_field(doc, "name", source)),
        description=str(doc.get("description", "")),
        speed_neutral=_template(_field(sp, "neutral", source), source, "speed.neutral"),
        speed_emotional=_template(_field(sp, "emotional", source), source, "speed.emotional"),
        amplitude_neutral=_amplitudes(_field(amp, "neutral", source), source,
                                      "amplitude.neutral"),
        amplitude_emotional=_amplitudes(_field(amp, "emotional", source), source,
                                        "amplitude.emotional"),
        settings=settings,
        provenance=Provenance(sources, prov.get("styler_version", ""),
                              prov.get("attribution", ""), prov.get("license", ""),
                              prov.get("command", "")),
        components=_components(comp_doc, source) if comp_doc is not None else None,
    )


def read_transform(path: str | Path) -> Transform:
    """Read a transform JSON file."""
    path = Path(path)
    return transform_from_dict(_read_json(path, TRANSFORM_FORMAT, TRANSFORM_READS), str(path))


def write_transform(t: Transform, path: str | Path) -> Path:
    """Write a transform JSON file (atomically)."""
    path = Path(path)
    if path.suffix.lower() != ".json":
        raise InputError("a transform is written as .json", source=str(path))
    return write_atomic(path, json.dumps(transform_to_dict(t), indent=1) + "\n")
