"""The tolerances the part is judged against: machine defaults, then the program, then the CLI.

Four tolerances, each a length with its unit, judged per feature of the finished part
(:mod:`spindle_sync.features`, :mod:`spindle_sync.verdict`):

``form``
    p-p of the finished radius against the commanded shape (a profile, or a circle), um;
``diameter``
    the feature's mean diameter against the commanded diameter, um (either way);
``concentricity``
    TIR of the feature about the datum axis (the blank's axis), um;
``mark``
    the deepest mark a micro-retract (M151) leaves on a feature, um.

The machine config holds the defaults (``[tolerances]``, :class:`gcode_ext.machine.ToleranceDefaults`);
a program may set its own with a ``(piezoturn tolerance form=0.3um)`` line, and the command line
with ``--tolerance form=0.3um,diameter=2um``; the later source wins key by key, and each value
remembers where it came from.  One parser reads both (:func:`parse_tolerance_items`).

Examples
--------
>>> parse_tolerance_items("form=0.3um,diameter=0.002mm")
{'form_um': 0.3, 'diameter_um': 2.0}
>>> parse_tolerance_items("form=0.3")
Traceback (most recent call last):
...
ValueError: tolerance 'form': expected a length with its unit (um or mm), e.g. form=0.3um, got '0.3'
>>> t = Tolerances.of_machine(None).with_values({"form_um": 0.3}, "--tolerance")
>>> t.form_um, t.source("form_um"), t.source("diameter_um")
(0.3, '--tolerance', 'machine config')
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, fields, replace

__all__ = ["Tolerances", "TOLERANCE_KEYS", "parse_tolerance_items", "MAX_TOLERANCE_UM"]

TOLERANCE_KEYS = ("form", "diameter", "concentricity", "mark")
"""The names a program or the CLI uses, each ``NAME_um`` in the machine config."""

MAX_TOLERANCE_UM = 10000.0
"""Largest tolerance accepted, um (10 mm: beyond it a number is a typo)."""

_UNITS = {"um": 1.0, "µm": 1.0, "mm": 1000.0}
_ITEM = re.compile(r"^\s*([A-Za-z_-]+)\s*=\s*([^\s]*?)\s*(um|µm|mm)?\s*$")


@dataclass(frozen=True)
class Tolerances:
    """The tolerances in force, um, and where each came from.

    Attributes
    ----------
    form_um, diameter_um, concentricity_um, mark_um : float
        See the module docstring.
    sources : tuple of (str, str)
        ``(key, where)`` for every key not from the machine config (``"program line 4"``,
        ``"--tolerance"``).
    """
    form_um: float
    diameter_um: float
    concentricity_um: float
    mark_um: float
    sources: tuple = field(default=())

    @classmethod
    def of_machine(cls, machine) -> "Tolerances":
        """The machine config's defaults (``machine.tolerances``; None: the schema's defaults)."""
        d = getattr(machine, "tolerances", None)
        if d is None:
            from gcode_ext.machine import ToleranceDefaults
            d = ToleranceDefaults()
        return cls(**{f"{k}_um": float(getattr(d, f"{k}_um")) for k in TOLERANCE_KEYS})

    @classmethod
    def from_dict(cls, doc: dict, machine=None) -> "Tolerances":
        """Back from :meth:`as_dict` (a log header); keys it lacks from ``machine``."""
        base = cls.of_machine(machine)
        vals = {f"{k}_um": float(doc[f"{k}_um"]) for k in TOLERANCE_KEYS if f"{k}_um" in doc}
        src = tuple(sorted((str(k), str(v)) for k, v in dict(doc.get("sources", {})).items()))
        return replace(base, **vals, sources=src)

    def with_values(self, values: dict, where: str) -> "Tolerances":
        """These tolerances with ``values`` (``{"form_um": 0.3}``) from ``where``."""
        if not values:
            return self
        src = dict(self.sources)
        src.update({k: where for k in values})
        return replace(self, **values, sources=tuple(sorted(src.items())))

    def source(self, key: str) -> str:
        """Where ``key`` (``"form_um"``) came from."""
        return dict(self.sources).get(key, "machine config")

    def as_dict(self) -> dict:
        """JSON-ready form: the values, um, and the non-default sources."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "sources"}
        out["sources"] = dict(self.sources)
        return out

    def text(self) -> str:
        """One line for the summary: ``form 0.5 um, diameter 1 um, ...`` with the sources."""
        parts = []
        for k in TOLERANCE_KEYS:
            key = f"{k}_um"
            where = self.source(key)
            parts.append(f"{k} {getattr(self, key):g} um" +
                         ("" if where == "machine config" else f" ({where})"))
        return ", ".join(parts)


def parse_tolerance_items(text: str) -> dict[str, float]:
    """``form=0.3um,diameter=2um`` (commas or blanks between items) -> ``{"form_um": 0.3, ...}``.

    Parameters
    ----------
    text : str

    Returns
    -------
    dict
        Key ``NAME_um`` -> value, um.

    Raises
    ------
    ValueError
        One line naming the item and what was expected.
    """
    items = [t for t in re.split(r"[,\s]+", text.strip()) if t]
    if not items:
        raise ValueError("expected NAME=VALUE items, e.g. form=0.3um,diameter=2um "
                         f"(names: {', '.join(TOLERANCE_KEYS)})")
    out: dict[str, float] = {}
    for item in items:
        m = _ITEM.match(item)
        if not m:
            raise ValueError(f"expected NAME=VALUE with a unit, e.g. form=0.3um, got {item!r}")
        name, num, unit = m.group(1).lower(), m.group(2), m.group(3)
        if name not in TOLERANCE_KEYS:
            raise ValueError(f"unknown tolerance {name!r}: expected one of "
                             f"{', '.join(TOLERANCE_KEYS)}")
        if unit is None:
            raise ValueError(f"tolerance {name!r}: expected a length with its unit (um or mm), "
                             f"e.g. {name}=0.3um, got {num!r}")
        try:
            value = float(num) * _UNITS[unit]
        except ValueError:
            raise ValueError(f"tolerance {name!r}: expected a number, got {num!r}") from None
        if not (math.isfinite(value) and 0.0 < value <= MAX_TOLERANCE_UM):
            raise ValueError(f"tolerance {name!r}: expected a length above 0 and at most "
                             f"{MAX_TOLERANCE_UM:g} um, got {num}{unit}")
        out[f"{name}_um"] = value
    return out
