"""The piezo M-codes M150-M159 as actuator operations with their CNC context.

The language contract (``shared/DESIGN.md``, ``docs/m-codes.md``): actuator positions are
radial micrometres, positive into the work, relative to the tool position the CNC commands;
ramps are in spindle revolutions.  :func:`make_op` reads one M-code's words, fills in the
machine's defaults and checks each word's own rule; the rules that need the program's history
(stroke, profile at a rapid, ...) are in :mod:`gcode_ext.validate`.

Examples
--------
>>> from gcode_ext.machine import MachineConfig
>>> from gcode_ext.errors import Diagnostics
>>> from gcode_ext.source import Span
>>> d = Diagnostics()
>>> ctx = CncContext(spindle_mode="G97", spindle_dir="cw", rpm=1280.0,
...                  surface_speed_m_per_min=None, x_radius_mm=25.0, z_mm=0.0, motion="G1",
...                  feed_mm=0.05, feed_mode="per_rev", tool=1)
>>> op = make_op("M154", {"P": 30.0}, ctx, Span("e.ngc", 7, 1, 5), MachineConfig(), d)
>>> op.kind, op.params["pp_um"], op.params["lobes"], op.params["ramp_revs"]
('profile', 30.0, 2.0, 1.0)
>>> round(op.context.diameter_mm, 1), d.has_errors
(50.0, False)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from gcode_ext.errors import Diagnostics
from gcode_ext.machine import MachineConfig
from gcode_ext.source import Span

__all__ = ["OP_CODES", "OP_WORDS", "CncContext", "ActuatorOp", "make_op"]

OP_CODES = {"M150": "cut", "M151": "retract", "M152": "speed_reduction",
            "M153": "speed_restore", "M154": "profile", "M155": "profile_end",
            "M156": "profile_table", "M159": "wait"}

# Words each code reads: letter -> (parameter name, required).
OP_WORDS: dict[str, dict[str, tuple[str, bool]]] = {
    "M150": {"P": ("depth_um", True), "Q": ("ramp_revs", False)},
    "M151": {"P": ("retract_um", False)},
    "M152": {"P": ("percent", True)},
    "M153": {},
    "M154": {"P": ("pp_um", True), "Q": ("lobes", False), "R": ("phase_deg", False),
             "K": ("ramp_revs", False)},
    "M155": {"K": ("ramp_revs", False)},
    "M156": {"P": ("profile", True), "K": ("ramp_revs", False)},
    "M159": {"Q": ("timeout_s", False)},
}


@dataclass(frozen=True)
class CncContext:
    """What the CNC is doing when it reaches an actuator operation.

    Parameters
    ----------
    spindle_mode : str
        ``'G96'`` (constant surface speed) or ``'G97'`` (rpm).
    spindle_dir : str
        ``'cw'``, ``'ccw'`` or ``'off'``.
    rpm : float
        Spindle speed at the present diameter (the G96 speed resolved and clamped).
    surface_speed_m_per_min : float or None
        The G96 surface speed, None in G97.
    x_radius_mm, z_mm : float
        Tool position (program coordinates).
    motion : str or None
        Motion mode in force (``'G1'``, ...).
    feed_mm : float
        Feed in force (mm/min or mm/rev per ``feed_mode``).
    feed_mode : str
        ``'per_min'``, ``'per_rev'`` or ``'inverse_time'``.
    tool : int
        Tool in the spindle/turret.
    """

    spindle_mode: str
    spindle_dir: str
    rpm: float
    surface_speed_m_per_min: float | None
    x_radius_mm: float
    z_mm: float
    motion: str | None
    feed_mm: float
    feed_mode: str
    tool: int

    @property
    def diameter_mm(self) -> float:
        """Present diameter, twice the tool radius."""
        return 2.0 * abs(self.x_radius_mm)

    def as_dict(self) -> dict:
        """JSON-ready form (units in the keys)."""
        return {"spindle_mode": self.spindle_mode, "spindle_dir": self.spindle_dir,
                "rpm": self.rpm, "surface_speed_m_per_min": self.surface_speed_m_per_min,
                "diameter_mm": self.diameter_mm, "x_radius_mm": self.x_radius_mm,
                "z_mm": self.z_mm, "motion": self.motion, "feed_mm": self.feed_mm,
                "feed_mode": self.feed_mode, "tool": self.tool}

    @classmethod
    def from_dict(cls, data: dict) -> "CncContext":
        """Inverse of :meth:`as_dict`."""
        keys = ("spindle_mode", "spindle_dir", "rpm", "surface_speed_m_per_min", "x_radius_mm",
                "z_mm", "motion", "feed_mm", "feed_mode", "tool")
        return cls(**{k: data[k] for k in keys})


@dataclass(frozen=True)
class ActuatorOp:
    """One actuator operation, in program execution order.

    Parameters
    ----------
    kind : str
        ``cut``, ``retract``, ``speed_reduction``, ``speed_restore``, ``profile``,
        ``profile_end`` or ``wait`` (see :data:`OP_CODES`).
    code : str
        The M-code, ``'M150'`` ... ``'M159'``.
    params : dict
        Word values with defaults filled in, keyed with their unit: ``depth_um``,
        ``ramp_revs``, ``retract_um``, ``percent``, ``pp_um``, ``lobes``, ``phase_deg``,
        ``timeout_s``; ``speed_reduction``/``speed_restore`` also carry ``rpm`` (the speed
        the CNC is given).
    sync_index : int
        1-based position among the program's synchronization points, as published to the
        add-on at run time.
    span : Span
        Where the M-code is.
    source_line : str
        The text of its line.
    context : CncContext
        The CNC's state at the block.
    """

    kind: str
    code: str
    params: dict = field(hash=False)
    sync_index: int
    span: Span
    source_line: str
    context: CncContext


def make_op(code: str, words: dict[str, float], context: CncContext, span: Span,
            machine: MachineConfig, diagnostics: Diagnostics, *, sync_index: int = 0,
            source_line: str = "", word_spans: dict[str, Span] | None = None) -> ActuatorOp | None:
    """Build the operation of one M150-M159 block, reporting every word rule it breaks.

    Parameters
    ----------
    code : str
        ``'M150'`` ... ``'M159'``.
    words : dict
        Letter -> value of the block's other words.
    context : CncContext
        CNC state at the block.
    span : Span
        Span of the M word (diagnostics point here unless a word's own span is known).
    machine : MachineConfig
        Supplies the defaults (``machine.mcodes``).
    diagnostics : Diagnostics
        Receives errors ``E_MISSING_WORD``, ``E_LOBES``, ``E_NEGATIVE_RAMP``,
        ``E_PERCENT_RANGE``, ``E_TIMEOUT``, ``E_NEGATIVE_RETRACT``.
    sync_index : int
        Index to give the operation.
    source_line : str
        Text of the line, for the caret.
    word_spans : dict, optional
        Letter -> span of that word, to point at the offending word.

    Returns
    -------
    ActuatorOp or None
        None when a rule was broken (the diagnostics say which).
    """
    spec = OP_WORDS[code]
    defaults = machine.mcodes
    spans = word_spans or {}
    ok = True

    def err(c: str, msg: str, letter: str | None = None) -> None:
        nonlocal ok
        ok = False
        diagnostics.error(c, msg, spans.get(letter, span) if letter else span, source_line)

    for letter, (name, required) in spec.items():
        if required and letter not in words:
            err("E_MISSING_WORD", f"{code} needs a {letter} word ({_describe(code, name)})")
    params: dict[str, float] = {}
    for letter, (name, _) in spec.items():
        if letter in words:
            params[name] = float(words[letter])
    if code == "M150":
        params.setdefault("ramp_revs", defaults.ramp_revs)
    elif code == "M151":
        params.setdefault("retract_um", defaults.retract_um)
        if params["retract_um"] < 0:
            err("E_NEGATIVE_RETRACT", f"M151 P {params['retract_um']:g}: the retract distance "
                "is a positive number of um away from the work", "P")
    elif code == "M152":
        pct = params.get("percent")
        if pct is not None and not (1.0 <= pct <= 100.0):
            err("E_PERCENT_RANGE", f"M152 P {pct:g}: the speed reduction is a percentage "
                "of the present speed, 1 to 100", "P")
    elif code == "M154":
        params.setdefault("lobes", defaults.lobes)
        params.setdefault("phase_deg", defaults.phase_deg)
        params.setdefault("ramp_revs", defaults.profile_ramp_revs)
        lobes = params["lobes"]
        if lobes < 1 or abs(lobes - round(lobes)) > 1e-9:
            err("E_LOBES", f"M154 Q {lobes:g}: the number of lobes per revolution must be a "
                "whole number of at least 1", "Q")
        if "pp_um" in params and params["pp_um"] < 0:
            err("E_NEGATIVE_AMPLITUDE", f"M154 P {params['pp_um']:g}: the peak-to-peak "
                "amplitude cannot be negative (use R to shift the phase)", "P")
    elif code == "M155":
        params.setdefault("ramp_revs", defaults.profile_ramp_revs)
    elif code == "M156":
        params.setdefault("ramp_revs", defaults.profile_ramp_revs)
        number = params.get("profile")
        if number is not None and not (1 <= number <= 9999 and number == math.floor(number)):
            err("E_PROFILE_NUMBER", f"M156 P {number:g}: the profile number is a whole number "
                "1-9999, the name of its file (profiles/<P>.toml or .csv)", "P")
    elif code == "M159":
        params.setdefault("timeout_s", defaults.wait_timeout_s)
        if params["timeout_s"] <= 0:
            err("E_TIMEOUT", f"M159 Q {params['timeout_s']:g}: the timeout must be a positive "
                "number of seconds", "Q")
    if "ramp_revs" in params and params["ramp_revs"] < 0:
        letter = "Q" if code == "M150" else "K"
        err("E_NEGATIVE_RAMP", f"{code} {letter} {params['ramp_revs']:g}: a ramp is a number of "
            "spindle revolutions and cannot be negative", letter)
    for name, value in params.items():
        if not math.isfinite(value):
            err("E_NOT_FINITE", f"{code}: {name} is not a finite number")
    if not ok:
        return None
    return ActuatorOp(OP_CODES[code], code, params, sync_index, span, source_line, context)


def _describe(code: str, name: str) -> str:
    return {
        ("M150", "depth_um"): "the actuator position in um, negative for a stand-off",
        ("M152", "percent"): "the spindle speed as a percentage of the present speed",
        ("M154", "pp_um"): "the profile's peak-to-peak amplitude in um",
        ("M156", "profile"): "the number of the profile file, profiles/<P>.toml or .csv",
    }.get((code, name), name)
