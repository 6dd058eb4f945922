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
            "main(sys.argv[1:])\n"
            "print(' '.join(sorted({m.split('.')[0] for m in sys.modules})), file=sys.stderr)")
    proc = subprocess.run([sys.executable, "-c", code, *argv], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    return set(proc.stderr.strip().splitlines()[-1].split())


def test_help_lists_every_command_with_its_summary_and_imports_nothing_heavy(capsys):
    assert main(["--help"]) == 0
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
    assert main(["expand", "--help"]) == 0
    assert "-o" in capsys.readouterr().out


def test_unknown_command_is_a_usage_error_on_one_line(capsys):
    assert main(["chek", "a.ngc"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1
    assert "invalid choice: 'chek'" in err and "piezoturn --help" in err


# ------------------------------------------------------------------------- issue 14: no traceback
import os  # noqa: E402
import signal  # noqa: E402
import textwrap  # noqa: E402

EXAMPLE = str(ROOT / "examples" / "elliptical-disk.ngc")


def _one_line(capsys, argv, code):
    """Run piezoturn ARGV; its exit status is ``code`` and stderr is one line, stdout empty."""
    assert main(argv) == code
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and "Traceback" not in err, err
    return err


@pytest.mark.parametrize("argv, words", [
    (["simulate", EXAMPLE, "--blank", "-5"], "--blank: expected a blank diameter above 0"),
    (["simulate", EXAMPLE, "--tool-width", "0"], "--tool-width: expected a tool width above 0"),
    (["simulate", EXAMPLE, "--speed-error", "200"], "--speed-error: expected a speed error in -50 .. 50 %"),
    (["simulate", EXAMPLE, "--speed-ripple", "nan"], "--speed-ripple: expected a speed ripple in 0 .. 50 %, got nan"),
    (["simulate", EXAMPLE, "--part-z", "0,-20"], "--part-z: expected ZMIN below ZMAX"),
    (["simulate", EXAMPLE, "--part-z", "-20"], "--part-z: expected ZMIN,ZMAX"),
    (["simulate", EXAMPLE, "--eccentricity", "5@x"], "--eccentricity: expected a phase in deg"),
    (["simulate", EXAMPLE, "--seed", "-1"], "--seed: expected a seed in 0 .. 4294967295"),
    (["excite", "-o", "x.csv", "--seconds", "1e9"], "--seconds: expected a duration above 0 and at most 600 s"),
    (["identify", "x.csv", "--max-delay", "-1"], "--max-delay: expected a delay in 0 .. 50 ticks"),
    (["run", EXAMPLE, "--silence-timeout-ms", "0"], "--silence-timeout-ms: expected a timeout in 10 .. 60000 ms"),
    (["linuxcnc", "run", EXAMPLE, "--port", "70000"], "--port: expected a TCP port in 1 .. 65535"),
    (["linuxcnc", "run", EXAMPLE, "--law", "bangbang"], "--law: expected one of rst+zpetc"),
    (["rtd-latency", "--rate-hz", "1e6"], "--rate-hz: expected a tick rate in 100 .. 20000 Hz"),
    (["rtd-latency", "--daemon-args", "--cpu '1"], "--daemon-args: expected daemon options"),
    (["check"], "the following arguments are required: program"),
])
def test_a_bad_argument_is_one_line_naming_the_range_exit_2(capsys, argv, words):
    err = _one_line(capsys, argv, 2)
    assert words in err and err.startswith(f"piezoturn {argv[0]}: error: argument ") \
        or "required" in words, err
    assert f"(see: piezoturn {argv[0]} --help)" in err


@pytest.mark.parametrize("argv, attr, value", [
    (["simulate", EXAMPLE, "--part-z", "-20,0"], "part_z", (-20.0, 0.0)),
    (["simulate", EXAMPLE, "--part-z", "-20.5,-0.5"], "part_z", (-20.5, -0.5)),
    (["simulate", EXAMPLE, "--part-z=-20,0"], "part_z", (-20.0, 0.0)),
    (["simulate", EXAMPLE, "--speed-error", "-1.5"], "speed_error", -1.5),
    (["simulate", EXAMPLE, "--speed-error", "-1e-1"], "speed_error", -0.1),
    (["simulate", EXAMPLE, "--eccentricity", "5@-90"], "eccentricity", (5.0, -90.0)),
])
def test_negative_values_after_an_option(argv, attr, value):
    """Lathe Z is normally negative: `--part-z -20,0` is a value, not an unknown option."""
    args = build_parser(argv).parse_args(argv)
    assert getattr(args, attr) == value


@pytest.mark.parametrize("argv", [
    ["check", "nope.ngc"], ["expand", "nope.ngc", "-o", "out"], ["simulate", "nope.ngc"],
    ["run", "nope.ngc"], ["report", "nope.jsonl"], ["identify", "nope.csv"],
    ["linuxcnc", "run", "nope.ngc"],
])
def test_a_missing_input_file_is_exit_2_from_every_command(capsys, tmp_path, monkeypatch, argv):
    monkeypatch.chdir(tmp_path)
    err = _one_line(capsys, argv, 2)
    assert "nope." in err and ("no such file" in err or "cannot read" in err), err


def test_a_directory_given_as_the_program_is_exit_2(capsys, tmp_path):
    err = _one_line(capsys, ["check", str(tmp_path)], 2)
    assert "it is a directory" in err


# ------------------------------------------------------------------------------ the streams
def test_check_puts_diagnostics_on_stderr_and_the_summary_on_stdout(capsys, tmp_path):
    prog = tmp_path / "p.ngc"
    prog.write_text("G21 G18 G7\nG97 S1280 M3\nM110\nG0 X10 Z1\nM5\nM2\n")  # a note: user M110
    assert main(["check", str(prog)]) == 0
    out, err = capsys.readouterr()
    assert out.count("\n") == 1 and "0 error(s)" in out and "p.ngc:" in out
    assert "M110" in err and "note" in err
    prog.write_text("G21 G18 G7\nG97 S1280 M3\nG0 G1 X100\nM2\n")
    assert main(["check", str(prog), "--json"]) == 1
    out, err = capsys.readouterr()
    import json
    assert json.loads(out)["ok"] is False                   # stdout: only the document
    assert "E_MODAL_CONFLICT" in err


def test_simulate_and_expand_failures_keep_the_convention(capsys, tmp_path):
    prog = tmp_path / "p.ngc"
    prog.write_text("G21 G18 G7\nG97 S1280 M3\nG0 G1 X100\nM2\n")
    for argv, word in ((["simulate", str(prog)], "not simulated"),
                       (["expand", str(prog), "-o", str(tmp_path / "o")], "not expanded"),
                       (["run", str(prog), "--log", str(tmp_path / "l.jsonl")], "not run")):
        assert main(argv) == 1
        out, err = capsys.readouterr()
        assert f"{word}: 1 error(s)" in out and "E_MODAL_CONFLICT" not in out
        assert "E_MODAL_CONFLICT" in err and word not in err


# ------------------------------------------------------------------------------ the outputs
def _never(*_a, **_k):
    raise AssertionError("the work started before the output was checked")


@pytest.mark.parametrize("command, option, target", [
    ("simulate", "--report", "/proc/piezoturn-report"),
    ("simulate", "--report", "FILE"),
    ("expand", "-o", "/proc/piezoturn-out"),
    ("expand", "-o", "FILE"),
    ("run", "--log", "DIR"),
    ("run", "--log", "/proc/x.jsonl"),
    ("run", "--report", "FILE"),
])
def test_outputs_are_checked_before_any_work(capsys, tmp_path, monkeypatch, command, option,
                                            target):
    import spindle_sync.commands.expand as expand
    import spindle_sync.prepare as prepare      # simulate and run import it when they run
    for module, name in ((prepare, "prepare"), (expand, "expand_program")):
        monkeypatch.setattr(module, name, _never)
    (tmp_path / "FILE").write_text("not yours to replace")
    (tmp_path / "DIR").mkdir()
    monkeypatch.chdir(tmp_path)
    err = _one_line(capsys, [command, EXAMPLE, option, target], 2)
    assert target.split("/")[-1] in err or "/proc" in err, err
    assert (tmp_path / "FILE").read_text() == "not yours to replace"


def test_expanded_files_are_readable_as_the_umask_says(tmp_path, capsys):
    old = os.umask(0o022)
    try:
        assert main(["expand", EXAMPLE, "-o", str(tmp_path)]) == 0
    finally:
        os.umask(old)
    for p in tmp_path.iterdir():
        assert p.stat().st_mode & 0o777 == 0o644, p


def test_a_killed_expand_leaves_nothing_the_next_run_does_not_remove(tmp_path, capsys):
    code = textwrap.dedent("""
        import os, signal, sys
        os.replace = lambda *a: os.kill(os.getpid(), signal.SIGKILL)   # killed before the rename
        from spindle_sync.cli import main
        main(sys.argv[1:])
    """)
    proc = subprocess.run([sys.executable, "-c", code, "expand", EXAMPLE, "-o", str(tmp_path)],
                          cwd=ROOT)
    assert proc.returncode == -signal.SIGKILL
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    assert main(["expand", EXAMPLE, "-o", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["elliptical-disk.cnc.ngc",
                                                          "elliptical-disk.job.json"]


# ----------------------------------------------------------------------- interrupted, internal
def test_ctrl_c_while_the_command_loads_is_exit_130_on_one_line(capsys, monkeypatch):
    import importlib

    def interrupted(name, *a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(importlib, "import_module", interrupted)
    err = _one_line(capsys, ["simulate", EXAMPLE], 130)
    assert err == "piezoturn: interrupted\n"


def test_ctrl_c_while_the_command_runs_is_exit_130_on_one_line(capsys, monkeypatch):
    import spindle_sync.commands.check as check

    def interrupted(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(check, "check_program", interrupted)
    assert _one_line(capsys, ["check", EXAMPLE], 130) == "piezoturn check: interrupted\n"


def test_a_real_sigint_during_start_up(tmp_path):
    """The signal itself, delivered while the command's modules are being imported."""
    code = textwrap.dedent("""
        import importlib, os, signal, sys
        # as on a terminal: a test run started in the background inherits SIGINT ignored
        signal.signal(signal.SIGINT, signal.default_int_handler)
        real = importlib.import_module
        def slow_start(name, *a, **k):
            os.kill(os.getpid(), signal.SIGINT)
            return real(name, *a, **k)
        importlib.import_module = slow_start
        from spindle_sync.cli import main
        sys.exit(main(sys.argv[1:]))
    """)
    proc = subprocess.run([sys.executable, "-c", code, "simulate", EXAMPLE], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 130
    assert proc.stderr == "piezoturn: interrupted\n" and proc.stdout == ""


def test_an_internal_error_is_one_line_and_can_show_its_traceback(capsys, monkeypatch):
    import spindle_sync.commands.check as check

    def broken(*a, **k):
        raise ZeroDivisionError("float division by zero")
    monkeypatch.setattr(check, "check_program", broken)
    err = _one_line(capsys, ["check", EXAMPLE], 1)
    assert "internal error: ZeroDivisionError: float division by zero" in err
    monkeypatch.setenv("PIEZOTURN_TRACEBACK", "1")
    with pytest.raises(ZeroDivisionError):
        main(["check", EXAMPLE])


def test_a_closed_stdout_is_quiet():
    """`piezoturn check --help | head -c0`: no BrokenPipeError, no "Exception ignored"."""
    proc = subprocess.Popen([sys.executable, "-c",
                             "import sys; from spindle_sync.cli import main; "
                             "sys.exit(main(['check', '--help']))"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()
    err = proc.stderr.read().decode()
    proc.wait(timeout=120)
    assert err == "" and proc.returncode in (0, 2)


def _config(tmp_path, kind, name, old, new):
    text = (ROOT / "configs" / kind / f"{name}.toml").read_text()
    assert old in text
    path = tmp_path / f"{kind}-broken.toml"
    path.write_text(text.replace(old, new, 1))
    return str(path)


def test_a_nan_stroke_no_longer_passes_check(tmp_path, capsys):
    """The issue: with max_um = nan the stroke check was off and a 90 um cut passed."""
    prog = tmp_path / "deep.ngc"
    prog.write_text("G21 G18 G7\nG97 S600 M3\nG0 X50 Z1\nM150 P90\nG4 P1\nM151\nM5\nM2\n")
    assert main(["check", str(prog)]) == 1                      # the bundled stroke: an error
    assert "E_STROKE" in capsys.readouterr().err
    act = _config(tmp_path, "actuators", "lathe", "max_um = 16.9", "max_um = nan")
    err = _one_line(capsys, ["check", str(prog), "--actuator", act], 2)
    assert "key 'stroke.max_um'" in err and "got nan" in err


def test_a_nan_timeout_never_reaches_the_cnc_program(tmp_path, capsys):
    mach = _config(tmp_path, "machines", "linuxcnc-sim-lathe", "wait_timeout_s = 10.0",
                   "wait_timeout_s = nan")
    out = tmp_path / "out"
    err = _one_line(capsys, ["expand", EXAMPLE, "--machine", mach, "-o", str(out)], 2)
    assert "key 'mcodes.wait_timeout_s'" in err
    assert not out.exists()


def test_a_report_left_by_a_killed_dry_run_is_cleared_by_the_next(tmp_path, capsys):
    stale = tmp_path / ".rep.h3k9x2q1.tmp"                # what output.atomic_directory makes
    stale.mkdir()
    (stale / "tracking.png").write_bytes(b"\x89PNG")
    prog = tmp_path / "bad.ngc"
    prog.write_text("G21 G18 G7\nG97 S1280 M3\nG0 G1 X100\nM2\n")
    assert main(["simulate", str(prog), "--report", str(tmp_path / "rep")]) == 1
    assert not stale.exists() and not (tmp_path / "rep").exists()
