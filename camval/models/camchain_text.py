"""Read a Kalibr camchain YAML's text: PyYAML where installed, else the subset Kalibr writes."""

from __future__ import annotations

from typing import Any

__all__ = ["parse_camchain"]


def parse_camchain(text: str) -> dict[str, Any]:
    """Parse a camchain: PyYAML where installed, else the flat subset Kalibr writes.

    PyYAML is not a camval dependency; without it, block mappings of ``key: value``
    lines and flow lists ``[a, b, ...]`` are read (what both camval and Kalibr write
    for the intrinsics), and block lists (Kalibr's ``T_cn_cnm1`` rows) are skipped.
    """
    try:
        import yaml
    except ImportError:
        pass
    else:
        try:
            return yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ValueError(str(exc)) from None
    doc: dict[str, Any] = {}
    cam: dict[str, Any] | None = None
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].rstrip()
        if not line.strip() or line.lstrip().startswith("-"):
            continue
        key, sep, value = line.strip().partition(":")
        if not sep:
            raise ValueError(f"not a 'key: value' line: {raw!r}")
        value = value.strip()
        if not line.startswith((" ", "\t")):
            cam = doc.setdefault(key, {})
            continue
        if cam is None:
            raise ValueError(f"an indented line before any camera: {raw!r}")
        if value.startswith("[") and value.endswith("]"):
            cam[key] = [v.strip() for v in value[1:-1].split(",") if v.strip()]
        else:
            cam[key] = value
    return doc
