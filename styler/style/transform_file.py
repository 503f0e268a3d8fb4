"""Transform files: an emotion as JSON (`"format": "styler.transform"`, version 3; version 1,
without the components beyond the paper, and version 2, learned from one pair and never tuned,
are still read). Version 3 adds `pooling` (a transform learned from several pairs: how many,
and the shrinkage), gating descriptors listed per source, the tempo source "stroke", and
`provenance.tuning` (the hand adjustments of `styler tune`). See `transform_to_dict`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from styler.errors import InputError
from styler.motion.files import read_document, required, write_atomic
from styler.motion.numbers import finite_number, not_a_number
from styler.robot.arm import CATEGORIES
from styler.style.components import REGISTRY
from styler.style.periods import Segmentation
from styler.style.speed import SpeedTemplate
from styler.style.transform import Components, LearnSettings, Provenance, Source, Transform

TRANSFORM_FORMAT = "styler.transform"
TRANSFORM_VERSION = 3
"""Version of the transform schema written; TRANSFORM_READS lists those read."""

TRANSFORM_READS = (1, 2, 3)


def _template_dict(t: SpeedTemplate) -> dict[str, Any]:
    return {"rate": t.rate, "path_length": round(t.path_length, 9),
            "duration": round(t.duration, 9), "rho": [round(float(v), 6) for v in t.rho]}


def _components_dict(components: Components) -> dict[str, Any]:
    """Each stored component's object, in the registry's order."""
    return {name: c.to_json(components[name]) for name, c in REGISTRY.items() if c.stored}


def transform_to_dict(t: Transform) -> dict[str, Any]:
    """The JSON document of a transform: templates, amplitudes, the components beyond the
    paper (when learned), settings and provenance."""
    seg = t.settings.segmentation
    extra = ({"components": _components_dict(t.components)}
             if t.components is not None else {})
    if t.pooling is not None:
        extra["pooling"] = dict(t.pooling)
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
            **({"tuned": {c: round(float(v), 9) for c, v in t.amplitude_tuned.items()}}
               if t.amplitude_tuned else {}),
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
            **({"tuning": list(t.provenance.tuning)} if t.provenance.tuning else {}),
        },
    }


def _template(doc: Any, source: str, field: str) -> SpeedTemplate:
    try:
        if not all(finite_number(doc[k]) for k in ("rate", "path_length")):
            raise ValueError
        if not_a_number(doc["rho"]) is not None:
            raise ValueError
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
        from styler.style.speed import BINS

        centres = (np.arange(BINS) + 0.5) / BINS
        rho = np.interp(centres, (np.arange(len(rho)) + 0.5) / len(rho), rho)
    return SpeedTemplate(rho, rate, length)


def _amplitudes(doc: Any, source: str, field: str) -> dict[str, float]:
    if not isinstance(doc, dict):
        raise InputError("must map categories to numbers", source=source, field=field)
    unknown = [k for k in doc if k not in CATEGORIES]
    if unknown:
        raise InputError(f"unknown category {unknown[0]!r} (use {', '.join(CATEGORIES)})",
                         source=source, field=field)
    out = {}
    for c in CATEGORIES:
        v = doc.get(c)
        if not finite_number(v) or v < 0:
            raise InputError(f"{c} must be a number >= 0", source=source, field=field)
        out[c] = float(v)
    return out


def _components(doc: Any, source: str) -> Components:
    """Every component's params from the "components" object (each stored one is required)."""
    if not isinstance(doc, dict):
        raise InputError("must be an object", source=source, field="components")
    stored = [name for name, c in REGISTRY.items() if c.stored]
    unknown = [k for k in doc if k not in stored]
    if unknown:
        raise InputError(f"unknown component {unknown[0]!r} (use {', '.join(stored)})",
                         source=source, field="components")
    out = {}
    for name, c in REGISTRY.items():
        if not c.stored:
            out[name] = None
        elif name not in doc and c.unchanged() is not None:
            out[name] = c.unchanged()
        else:
            out[name] = c.from_json(required(doc, name, source), source)
    return out


def _derived(key: str, value: Any, derived: Any, source: str) -> None:
    """A field written for the reader but derived on reading (`derived`, a number or a mapping
    of them): refused unless it says the same, so that editing it is not silently ignored."""
    field = f"{'speed' if key == 'duration_ratio' else 'amplitude'}.{key}"
    if isinstance(derived, dict):
        if not isinstance(value, dict):
            raise InputError(f"must map {', '.join(derived)} to numbers", source=source,
                             field=field)
        odd = [f"unknown category {k!r}" for k in value if k not in derived]
        odd += [f"{k} missing" for k in derived if k not in value]
        if odd:
            raise InputError(f"{odd[0]} (use {', '.join(derived)})", source=source, field=field)
        pairs = [(f"{field}.{k}", value[k], derived[k]) for k in derived]
    else:
        pairs = [(field, value, derived)]
    of = ("speed.emotional / speed.neutral" if key == "duration_ratio"
          else "amplitude.emotional / amplitude.neutral")
    for name, v, d in pairs:
        if not (finite_number(v) and v > 0):
            raise InputError("must be a positive number", source=source, field=name)
        if abs(v - d) > 1e-6 * max(1.0, abs(d)):
            raise InputError(f"{v:g} is not {of} ({d:.6g}): it is derived from them, not read "
                             "(change those, or use styler tune)", source=source, field=name)


def transform_from_dict(doc: dict[str, Any], source: str = "") -> Transform:
    """A transform from its JSON document, validated (the derived ratios, written for the
    reader, must agree with what they are derived from)."""
    sp, amp = required(doc, "speed", source), required(doc, "amplitude", source)
    name = required(doc, "name", source)
    if not isinstance(name, str) or not name.strip():
        raise InputError("must be a non-empty string", source=source, field="name")
    settings_doc = doc.get("settings", {}).get("segmentation", {})
    comp_doc = doc.get("components")
    components = _components(comp_doc, source) if comp_doc is not None else None
    try:
        seg = Segmentation(**settings_doc)
        tempo_source = components["tempo"].source if components is not None else "both"
        settings = LearnSettings(seg, amp.get("source", "mean"),
                                 sp.get("template_period", "longest"), tempo_source)
    except TypeError as e:
        raise InputError(str(e), source=source, field="settings") from None
    except InputError as e:
        raise e.at(source) from None
    prov = doc.get("provenance", {})
    pooling = doc.get("pooling")
    if pooling is not None and not isinstance(pooling, dict):
        raise InputError("must be an object", source=source, field="pooling")
    tuning = prov.get("tuning", [])
    if not isinstance(tuning, list) or not all(isinstance(x, str) for x in tuning):
        raise InputError("must list strings", source=source, field="provenance.tuning")
    sources = tuple(Source(s.get("role", ""), s.get("file", ""), s.get("sha256", ""))
                    for s in prov.get("sources", []))
    transform = Transform(
        name=name,
        description=str(doc.get("description", "")),
        speed_neutral=_template(required(sp, "neutral", source), source, "speed.neutral"),
        speed_emotional=_template(required(sp, "emotional", source), source, "speed.emotional"),
        amplitude_neutral=_amplitudes(required(amp, "neutral", source), source,
                                      "amplitude.neutral"),
        amplitude_emotional=_amplitudes(required(amp, "emotional", source), source,
                                        "amplitude.emotional"),
        settings=settings,
        provenance=Provenance(sources, prov.get("styler_version", ""),
                              prov.get("attribution", ""), prov.get("license", ""),
                              prov.get("command", ""), tuple(tuning)),
        components=components,
        pooling=pooling,
        amplitude_tuned=(_amplitudes(amp["tuned"], source, "amplitude.tuned")
                         if "tuned" in amp else None),
    )
    for key, part, derived in (("duration_ratio", sp, transform.duration_ratio),
                               ("ratio", amp, transform.amplitude_ratio)):
        if key in part:
            _derived(key, part[key], derived, source)
    return transform


def read_transform(path: str | Path) -> Transform:
    """Read a transform JSON file."""
    path = Path(path)
    return transform_from_dict(read_document(path, TRANSFORM_FORMAT, TRANSFORM_READS), str(path))


def write_transform(t: Transform, path: str | Path) -> Path:
    """Write a transform JSON file (atomically)."""
    path = Path(path)
    if path.suffix.lower() != ".json":
        raise InputError("a transform is written as .json", source=str(path))
    return write_atomic(path, json.dumps(transform_to_dict(t), indent=1) + "\n")
