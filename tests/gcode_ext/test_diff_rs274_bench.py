"""bench/diff_rs274.py, the whole differential set: its driver on a few random programs.

The bench is the acceptance run (10,000 random programs); these tests show that it reports
what it finds: a clean run exits 0 with its counts, an unexplained difference or a crash of
our checker is printed with the program's name and exits 1.
"""

import importlib.util
import pathlib
import sys

import pytest

from _rs274 import RS274

pytestmark = pytest.mark.skipif(RS274 is None, reason="rs274 not installed (linuxcnc-uspace)")

_PATH = pathlib.Path(__file__).resolve().parents[2] / "bench" / "diff_rs274.py"
_spec = importlib.util.spec_from_file_location("diff_rs274", _PATH)
diff_rs274 = importlib.util.module_from_spec(_spec)
# The pool's workers find the job function by its module name.
sys.modules["diff_rs274"] = diff_rs274
_spec.loader.exec_module(diff_rs274)


def _counts(out: str) -> dict:
    line = next(l for l in out.splitlines() if l.startswith("programs="))
    return dict(f.split("=") for f in line.split())


def test_a_clean_run_counts_its_programs_and_exits_0(capsys):
    rc = diff_rs274.main(["--programs", "4", "--seed", "7", "--workers", "1", "--no-shipped"])
    counts = _counts(capsys.readouterr().out)
    assert rc == 0
    assert (counts["programs"], counts["shipped"], counts["random"], counts["unexplained"]) \
        == ("4", "0", "4", "0")


def test_an_unexplained_difference_is_printed_and_exits_1(capsys, monkeypatch):
    def compare(text, subroutine_path=()):
        return [diff_rs274.dif.Difference("motion", "move 1 differs by 0.01 mm")]
    # The pool forks: its workers see the patched comparison.
    monkeypatch.setattr(diff_rs274.dif, "compare", compare)
    rc = diff_rs274.main(["--programs", "2", "--workers", "1", "--no-shipped"])
    out = capsys.readouterr().out
    assert rc == 1
    assert "UNEXPLAINED random seed 0: motion: move 1 differs by 0.01 mm" in out
    assert _counts(out)["unexplained"] == "2"


def test_a_crash_of_the_checker_is_a_finding(monkeypatch):
    def compare(text, subroutine_path=()):
        raise ZeroDivisionError("float division by zero")
    monkeypatch.setattr(diff_rs274.dif, "compare", compare)
    name, diffs = diff_rs274._one(("random seed 3", "G0 X1\n", ()))
    assert name == "random seed 3"
    assert diffs == [("crash", "ZeroDivisionError: float division by zero", None)]
