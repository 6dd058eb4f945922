"""Which dialect a program looks written in, from its first lines (for a hint).

A Fanuc program checked as LinuxCNC gives a pile of errors (and a LinuxCNC one checked as
Fanuc too); the hint names the machine to check it with instead.  The evidence is a handful of
constructs only one of the two dialects has; two different ones make the guess.

Examples
--------
>>> looks_like(["%", "O0001 (SHAFT)", "G50 S2000", "G00 U-2. W1."])
('fanuc', ['% and an O number', 'G50 S clamp', 'U/W incremental words'])
>>> looks_like(["o<rough> sub", "G7 G18", "#<dia> = 20"])[0]
'linuxcnc'
>>> looks_like(["G0 X10 Z2", "G1 Z-5 F0.1"])
(None, [])
"""

from __future__ import annotations

import functools
import re

__all__ = ["looks_like", "HINT_LINES", "hint_message"]

HINT_LINES = 200     # lines of the program looked at

# Constructs only one dialect has: (what, regular expression).
_FANUC = [
    ("G50 S clamp", r"G0*50\s*S"),
    ("U/W incremental words", r"(?<![A-Z#<])[UW]\s*-?\d"),
    ("G99 feed per revolution", r"G99(?!\d)"),
    ("M98/M99 subprograms", r"M9[89](?!\d)"),
    ("Macro B IF[...]GOTO / WHILE[...]DO", r"\b(IF\s*\[.*\]\s*(GOTO|THEN)|WHILE\s*\[.*\]\s*DO)"),
    ("G71-G76 with P and Q", r"G7[0-6](?!\d).*P\d+.*Q\d+"),
]
_LINUXCNC = [
    ("o-words (o100 sub/if/while, o<name>)",
     r"^\s*(N\d+\s*)?o\s*(<[^>]*>|\d+)\s*(sub|endsub|call|if|while|do|repeat|else|endif)"),
    ("named parameters #<name>", r"#\s*<"),
    ("G7/G8 diameter mode", r"G0*[78](?![\d.])"),
    ("G96 D rpm limit", r"G96\s*D"),
    ("(MSG, ...) messages", r"\(\s*(MSG|DEBUG|PRINT|ABORT)\s*,"),
    ("M62-M68 I/O", r"M6[2-8](?!\d)"),
    ("G33 K threads", r"G33\s*.*K"),
]


@functools.cache
def _patterns() -> dict:
    # Compiled when a hint is wanted (a check with errors), not when the module is imported.
    return {d: [(name, re.compile(rx, re.I)) for name, rx in table]
            for d, table in (("fanuc", _FANUC), ("linuxcnc", _LINUXCNC))}


_COMMENT = re.compile(r"\([^)]*\)|;.*")


def looks_like(lines: list[str]) -> tuple[str | None, list[str]]:
    """``(dialect, evidence)``: ``'fanuc'``, ``'linuxcnc'`` or None, and what was seen."""
    code_lines = [ln for ln in lines[:HINT_LINES]]
    stripped = [ln.strip() for ln in code_lines if ln.strip()]
    seen = {"fanuc": [], "linuxcnc": []}
    if len(stripped) >= 2 and stripped[0].startswith("%") and re.match(r"O\s*\d+", stripped[1], re.I):
        seen["fanuc"].append("% and an O number")
    for dialect, table in _patterns().items():
        for name, pattern in table:
            for ln in code_lines:
                text = ln if name.startswith("(MSG") else _COMMENT.sub("", ln)
                if pattern.search(text):
                    seen[dialect].append(name)
                    break
    best = max(seen, key=lambda k: len(seen[k]))
    other = "linuxcnc" if best == "fanuc" else "fanuc"
    if len(seen[best]) >= 2 and len(seen[best]) > len(seen[other]):
        return best, seen[best]
    return None, []


def hint_message(checked_as: str, looks: str, evidence: list[str]) -> str:
    """The note's text."""
    machine = "fanuc-lathe" if looks == "fanuc" else "linuxcnc-sim-lathe"
    names = {"fanuc": "Fanuc", "linuxcnc": "LinuxCNC"}
    return (f"this program looks written for a {names[looks]} control ({', '.join(evidence)}) "
            f"but is checked as {names[checked_as]}: check it with a {names[looks]} machine, "
            f"e.g. piezoturn check --machine {machine}")
