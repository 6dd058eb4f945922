import numpy as np
import pytest

from spindle_sync.linuxcnc import telemetry as tm
from spindle_sync.linuxcnc.loader_link import RECORD_DTYPE
from spindle_sync.linuxcnc.pz_loader import FLAGS
from spindle_sync.linuxcnc.telemetry import compare, expected_start_rev, profile_phase_deg


def test_expected_start_follows_sync_previous_end_index_and_homing():
    assert expected_start_rev(sync_rev=2.3, prev_end_rev=None, align_index=False) == 2.3
    assert expected_start_rev(sync_rev=2.3, prev_end_rev=2.9, align_index=False) == 2.9
    assert expected_start_rev(sync_rev=2.3, prev_end_rev=2.9, align_index=True) == 3.0
    assert expected_start_rev(sync_rev=3.0, prev_end_rev=None, align_index=True) == 3.0
    assert expected_start_rev(sync_rev=-0.4, prev_end_rev=None, align_index=False,
                              earliest_rev=0.01) == 0.01


@pytest.mark.parametrize("r_deg", [0.0, 37.0, -89.5])
def test_profile_phase_of_a_shifted_ellipse(r_deg):
    th = np.arange(-0.37, 6.2, 0.0043)          # partial first and last revolutions
    pos = 10 * np.cos(2 * (2 * np.pi * th - np.deg2rad(r_deg))) + 3.0
    # ~233 samples per revolution, not a whole number: leakage of a few mdeg
    assert profile_phase_deg(th, pos, 2, np.ones(th.size, bool)) == pytest.approx(r_deg, abs=0.02)
    assert profile_phase_deg(th, pos, 2, np.zeros(th.size, bool)) is None


def _m(seen, start_err=0.0, phase=0.0, end_err=0.0):
    ops = [{"schedule_index": 0, "kind": "offset", "sync_index": 1, "line": 3, "ramp_revs": 1.0,
            "start_rev": 2.0, "start_error_rev": start_err, "end_error_rev": end_err,
            "duration_revs": 1.0}]
    return {"sync_points": [{"index": s, "rev": 0.0} for s in seen], "ops": ops,
            "profiles": [{"line": 4, "lobes": 2, "phase_deg": phase, "program_phase_deg": 0.0}]}


def test_compare_finds_each_kind_of_disagreement():
    assert compare(_m([1]), _m([1]), start_tol_rev=0.01)["ok"]
    assert "order" in compare(_m([1, 1]), _m([1]), start_tol_rev=0.01)["problems"][0]
    assert "never reached" in compare(_m([]), _m([1]), start_tol_rev=0.01)["problems"][0]
    skipped = compare(_m([2]), _m([1]), start_tol_rev=0.01)     # 1 was passed over, not missed
    assert skipped["ok"] and skipped["sync_points_skipped"] == [1]
    assert "rule" in compare(_m([1], start_err=0.05), _m([1]), start_tol_rev=0.01)["problems"][0]
    c = compare(_m([1], phase=1.5), _m([1]), start_tol_rev=0.01)
    assert not c["ok"] and c["profiles"][0]["difference_deg"] == pytest.approx(1.5)
    assert "ramp" in compare(_m([1], end_err=0.02), _m([1]), start_tol_rev=0.01)["problems"][0]


def test_an_event_is_right_when_it_falls_in_the_tick_the_rule_puts_it_in():
    rev = np.arange(0.0, 3.0, 0.004)              # 0.004 rev per tick
    tick = tm._tick(rev, 251)                      # (1.0, 1.004]
    assert tick == pytest.approx((1.0, 1.004))
    assert tm._gap(tick, (1.001, 1.001)) == 0.0    # the rule's instant inside the tick: right
    assert tm._gap(tick, (1.006, 1.009)) == pytest.approx(-0.002)   # a tick early
    assert tm._gap(tick, (0.990, 0.994)) == pytest.approx(0.006)    # late


def _ticks(n, **cols):
    rec = np.zeros(n, dtype=RECORD_DTYPE)
    for k, v in cols.items():
        rec[k] = v
    return {name: rec[name] for name in RECORD_DTYPE.names}


def test_lost_records_events_and_jitter_from_the_telemetry():
    t = _ticks(6, tick=[4294967294, 4294967295, 0, 1, 3, 4],
               flags=[0, FLAGS["armed"], FLAGS["armed"] | FLAGS["estop"], FLAGS["estop"], 0, 0])
    assert tm.ticks_lost(t) == 1                   # 2 is missing; the wrap is not a loss
    events = tm.record_events(t)
    assert [e["event"] for e in events] == ["machine off / e-stop",
                                            "job over (e-stop released, or cleared)"]
    j = tm.thread_jitter(np.array([0, 200_000, 200_500, 199_000, 2_000_000, 1_000]), 200_000)
    assert j["periods"] == 5 and j["max_ns"] == 1_800_000 and j["late_periods"] == 1


def test_the_index_grid_comes_from_the_latch():
    # the encoder counts 4096 per rev in its own frame; the index latched at count 1000
    revs = np.array([0.10, 0.30, 0.50])
    count = np.floor(revs * 4096).astype(np.uint32)
    t = _ticks(3, revs=revs, count=count, index_latch=[0, 1000, 1000], index_serial=[0, 1, 1])
    assert tm._index_origin_rev(t, 4096) == pytest.approx(1000 / 4096)


RETRACT_THEN_WAIT = """\
G21 G18 G7 G90 G40 G80
G97 S800 M3
G0 X80 Z1
G1 X60 F300
M150 P6 Q2
M159 Q5
G1 Z-1 F100
M151
M159 Q5
G0 X90
M5
M2
"""


def test_a_wait_behind_a_retract_starts_where_the_retract_ended_in_the_dry_run():
    # issue 11 item 8: the retract ends when the drive has withdrawn, which the dry run sees
    # as the next op beginning (LinuxCNC: its op index moving on); the wait queued behind it
    # starts there, by the rule, in both
    from spindle_sync.dryrun import run_dry
    from spindle_sync.prepare import prepare
    res = run_dry(prepare(RETRACT_THEN_WAIT, filename="rtw.ngc"))
    ops = tm.measure_dry_run(res)["ops"]
    retract, wait = ops[2], ops[3]
    assert (retract["kind"], wait["kind"]) == ("retract", "wait")
    assert retract["end_rev"] == wait["start_rev"]
    # the retract takes a while (0.05 rev at 800 rpm): the wait's sync point came before
    assert wait["start_rev"] - wait["sync_rev"] > 0.01
    for op in ops:
        assert abs(op["start_error_rev"]) <= tm.START_TOL_REV, op
