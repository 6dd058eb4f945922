"""Tests of the command line's start-up (spindle_sync.cli): only the command that runs is loaded."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from spindle_sync.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("numpy", "scipy", "control", "matplotlib")


def _modules_after(argv: list[str]) -> set[str]:
    """Top-level packages imported by ``piezoturn ARGV`` in a fresh interpreter."""
    code = ("import sys\nfrom spindle_sync.cli import main\n"
            "try:\n    main(sys.argv[1:])\nexcept SystemExit:\n    pass\n"
            "print(' '.join(sorted({m.split('.')[0] for m in sys.modules})), file=sys.stderr)")
    proc = subprocess.run([sys.executable, "-c", code, *argv], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    return set(proc.stderr.strip().splitlines()[-1].split())


def test_help_lists_every_command_with_its_summary_and_imports_nothing_heavy(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    for name in ("check", "expand", "simulate", "design", "run", "report", "linuxcnc"):
        assert f"    {name} " in out
    assert "Dry-run a program" in out               # the summary, read from the docstring
    loaded = _modules_after(["--help"])
    assert not loaded & set(HEAVY), loaded & set(HEAVY)


def test_check_loads_the_language_but_no_numerics():
    loaded = _modules_after(["check", "examples/elliptical-disk.ngc"])
    # Lark is loaded by the first line that needs the grammar: none in this program
    # (tests/gcode_ext/test_line_grammar.py).
    assert "gcode_ext" in loaded
    assert not loaded & set(HEAVY), loaded & set(HEAVY)


def test_a_command_help_registers_only_that_command(capsys):
    parser = build_parser(["expand", "--help"])
    sub = next(a for a in parser._actions if a.dest == "command")
    assert sub.choices["expand"].get_default("_run") is not None
    assert sub.choices["simulate"].get_default("_run") is None
    with pytest.raises(SystemExit):
        main(["expand", "--help"])
    assert "-o" in capsys.readouterr().out


def test_unknown_command_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["chek", "a.ngc"])
    assert exc.value.code == 2
    assert "invalid choice: 'chek'" in capsys.readouterr().err
