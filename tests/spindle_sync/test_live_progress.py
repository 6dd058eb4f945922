"""The live run's progress line (spindle_sync.live_progress): the source line the machinist
wrote (through the expansion's line map), the share of the program done and the time left; in
place on a terminal, a line now and then in a log, nothing with --json."""

import io

import pytest

from gcode_ext.expand import expand_program
from spindle_sync.live_progress import LiveProgress, ProgramClock, format_eta

SOURCE = """G21 G18 G7 G90 G94
G97 S600 M3
G0 X50 Z1
M150 P-5
G1 Z-10 F300
M150 P0
G1 Z-20 F300
M5
M2
"""


@pytest.fixture(scope="module")
def expansion():
    return expand_program(SOURCE, filename="p.ngc")


def _cnc_line_of(expansion, text):
    """The expanded program's line (1-based) holding ``text``."""
    return expansion.program_text.splitlines().index(text) + 1


def test_expanded_lines_map_back_to_the_source(expansion):
    clock = ProgramClock.for_expansion(expansion, SOURCE)
    # the handshake lines the expansion put in place of M150 P-5 belong to source line 4
    ops = [k for k, src in enumerate(expansion.line_map, 1) if src == 4]
    assert len(ops) >= 3
    for k in ops:
        clock.update(cnc_line=k, cnc_time_s=0.5)
        assert (clock.source_line, clock.source_text) == (4, "M150 P-5")
    clock.update(cnc_line=_cnc_line_of(expansion, "G1 Z-10 F300"), cnc_time_s=1.0)
    assert clock.source_line == 5


def test_percentage_and_eta_follow_the_moves(expansion):
    clock = ProgramClock.for_expansion(expansion, SOURCE)
    feed_10 = _cnc_line_of(expansion, "G1 Z-10 F300")
    feed_20 = _cnc_line_of(expansion, "G1 Z-20 F300")
    clock.update(cnc_line=feed_10, cnc_time_s=1.0)
    start = clock.fraction
    clock.update(cnc_line=feed_10, cnc_time_s=2.0)        # 1 s into a 2.2 s move
    assert clock.fraction > start
    clock.update(cnc_line=feed_20, cnc_time_s=3.5)
    mid = clock.fraction
    assert 0.3 < mid < 0.7                                  # two feeds of the same length
    clock.update(cnc_line=feed_20, cnc_time_s=20.0)
    assert clock.fraction == pytest.approx(1.0) and clock.eta_s == pytest.approx(0.0)
    assert format_eta(clock.eta_s) == "0:00"


def test_a_terminal_gets_the_line_in_place_a_log_now_and_then_json_nothing(expansion):
    class Tty(io.StringIO):
        def isatty(self):
            return True

    clock = ProgramClock.for_expansion(expansion, SOURCE)
    clock.update(cnc_line=_cnc_line_of(expansion, "G1 Z-10 F300"), cnc_time_s=1.5)
    tty = Tty()
    p = LiveProgress(clock, tty)
    p.show(sync=1, rpm=600.0, tracking_um=0.0123, force=True)
    p.close()
    out = tty.getvalue()
    assert out.startswith("\r") and out.endswith("\n")
    assert "line 5 G1 Z-10 F300" in out and "%" in out and "ETA" in out
    assert "600 rpm" in out and "+0.012 um" in out
    log = io.StringIO()
    p = LiveProgress(clock, log, every_s=5.0)
    for _ in range(50):
        p.show(sync=1, rpm=600.0, tracking_um=None)
    assert log.getvalue().count("\n") == 1 and "\r" not in log.getvalue()
    quiet = io.StringIO()
    p = LiveProgress(clock, quiet, enabled=False)
    p.show(sync=1, rpm=600.0, tracking_um=None, force=True)
    p.close()
    assert quiet.getvalue() == ""
