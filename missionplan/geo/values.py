"""Numbers as people and tools type them: lengths with units ("12", "12 m", "40 ft", "3.2km"), lists
of distances ("0.6,1.8,3.2,7.0km"), durations ("25min", "1h30m", "90 s") and POA values ("12%")."""

from __future__ import annotations

import math
import re

from missionplan.core.errors import InputError

FOOT_M = 0.3048
MILE_M = 1609.344
_LENGTH_UNITS = {"": 1.0, "m": 1.0, "meter": 1.0, "meters": 1.0, "metre": 1.0, "metres": 1.0, "km": 1000.0,
                 "ft": FOOT_M, "feet": FOOT_M, "foot": FOOT_M, "'": FOOT_M, "mi": MILE_M, "nm": 1852.0}
_LENGTH = re.compile(r"^\s*([-+]?\d+(?:[.,]\d+)?|[-+]?\.\d+)\s*([a-zA-Z']*)\s*$")
_DURATION_PART = re.compile(r"(\d+(?:\.\d+)?)\s*(hours?|hrs|hr|h|minutes?|mins|min|m|seconds?|secs|sec|s)",
                            re.IGNORECASE)
_DURATION_UNITS = {"h": 3600.0, "m": 60.0, "s": 1.0}


def parse_length_m(text) -> float | None:
    """A length in metres from ``12``, ``12 m``, ``12.5m``, ``40 ft``, ``40'``, ``3.2 km`` (None: not a length).

    OSM values such as ``12;15`` (several) take the first; a decimal comma is accepted.
    """
    if isinstance(text, bool) or text is None:
        return None
    if isinstance(text, (int, float)):
        return float(text) if math.isfinite(text) else None
    first = str(text).split(";")[0]
    m = _LENGTH.match(first)
    if not m:
        return None
    unit = _LENGTH_UNITS.get(m.group(2).lower())
    if unit is None:
        return None
    return float(m.group(1).replace(",", ".")) * unit


def parse_distances_m(text: str, option: str) -> list[float]:
    """Increasing distances in metres from ``0.6,1.8,3.2,7.0km`` (a unit at the end applies to every value)."""
    parts = [p.strip() for p in str(text).split(",") if p.strip()]
    m = re.search(r"[a-zA-Z']+\s*$", parts[-1]) if parts else None
    unit = m.group(0).strip() if m else "m"
    if m:
        parts[-1] = parts[-1][: m.start()].strip()
    out = []
    for p in parts:
        v = parse_length_m(p + unit) if not re.search(r"[a-zA-Z']", p) else parse_length_m(p)
        if v is None or v <= 0:
            raise InputError(None, option, f"{text!r}: {p!r} is not a positive distance")
        out.append(v)
    if any(b <= a for a, b in zip(out, out[1:])):
        raise InputError(None, option, f"{text!r}: the distances must increase")
    return out


def parse_duration_s(text: str, option: str) -> float:
    """Seconds from ``25min``, ``25 min``, ``1h30m``, ``90s``, ``0.5h`` or ``1:30`` (h:mm)."""
    s = str(text).strip().lower()
    hm = re.fullmatch(r"(\d+):([0-5]\d)", s)
    if hm:
        return int(hm.group(1)) * 3600.0 + int(hm.group(2)) * 60.0
    pos, total = 0, 0.0
    for m in _DURATION_PART.finditer(s):
        if s[pos:m.start()].strip():
            break
        total += float(m.group(1)) * _DURATION_UNITS[m.group(2)[0]]
        pos = m.end()
    if pos == 0 or s[pos:].strip() or total <= 0:
        raise InputError(None, option, f"{text!r} is not a duration (e.g. 25min, 1h30m, 90s)")
    return total


def parse_poa(value) -> float | None:
    """A POA value: a number, or a string such as ``"12"``, ``"0.12"`` or ``"12%"`` (None: not a number)."""
    if isinstance(value, bool) or value is None:
        return None
    if isinstance(value, (int, float)):
        return float(value) if math.isfinite(value) else None
    text = str(value).strip()
    scale = 0.01 if text.endswith("%") else 1.0
    try:
        v = float(text.rstrip("%").strip().replace(",", "."))
    except ValueError:
        return None
    return v * scale if math.isfinite(v) else None
