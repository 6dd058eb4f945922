"""Tests of the mock CNC (spindle_sync.mock_cnc): motion, spindle, encoder, handshakes, speed."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from actuator_rt.encoder_sim import EncoderSpec, encode
from gcode_ext.check import check_program
from gcode_ext.expand import expand_program
from gcode_ext.machine import MachineConfig
from gcode_ext.motion import arc_point
from spindle_sync.cnc_trace import MOTION_STATES, CncTrace
from spindle_sync.config import load_config
from spindle_sync.mock_cnc import (CncSettings, DelayedActuator, DoneFlag, MockCnc,
                                   encoder_spec_for)
from spindle_sync.spindle import SpindleSettings, surface_speed_rpm

ROOT = Path(__file__).resolve().parents[2]
DT_S = 0.0002            # 5 kHz, configs/actuators/lathe.toml
FAST = SpindleSettings(accel_rpm_per_s=1e6, max_rpm=6000.0)   # at speed within a tick


def run(program, *, chunk_ticks=50, **kwargs):
    cnc = MockCnc(program, dt_s=DT_S, **kwargs)
    trace = cnc.run(chunk_ticks=chunk_ticks, max_time_s=600.0)
    return cnc, trace


def seconds(mask) -> float:
    return float(np.count_nonzero(mask)) * DT_S


def test_feed_per_rev_takes_length_over_feed_times_speed():
    # 10 mm at 0.1 mm/rev and 600 rpm: 10 / (0.1 * 600 / 60) = 10 s
    cnc, t = run("G21 G18 G8 G90\nG97 S600 M3\nG0 X20 Z0\nG95 G1 Z-10 F0.1\nM5\nM2",
                 spindle=FAST)
    assert cnc.alarm is None and cnc.finished
    assert seconds(t.where("feed")) == pytest.approx(10.0, abs=2 * DT_S)
    feed = t.where("feed")
    assert np.allclose(t.speed_mm_per_s[feed], 1.0)
    assert t.z_mm[feed][-1] == -10.0 and t.x_mm[feed][-1] == 20.0


def test_feed_per_rev_uses_the_actual_speed():
    # 5 % fast spindle: the same 10 mm take 10 / 1.05 s and still 0.1 mm per revolution
    slow = SpindleSettings(accel_rpm_per_s=1e6, max_rpm=6000.0, speed_error_pct=5.0)
    _, t = run("G21 G18 G8\nG97 S600 M3\nG0 X20 Z0\nG95 G1 Z-10 F0.1\nM2", spindle=slow)
    feed = t.where("feed")
    assert seconds(feed) == pytest.approx(10.0 / 1.05, abs=2 * DT_S)
    revs = t.angle_rev[feed][-1] - t.angle_rev[feed][0]
    assert 10.0 / revs == pytest.approx(0.1, rel=1e-3)


def test_feed_per_minute_and_rapid_rate():
    m = MachineConfig()
    _, t = run("G21 G18 G8 G94\nG0 X0 Z-50.8\nG1 Z-60.8 F120\nM2")
    assert seconds(t.where("rapid")) == pytest.approx(50.8 / (m.motion.rapid_mm_per_min / 60.0),
                                                       abs=2 * DT_S)
    assert seconds(t.where("feed")) == pytest.approx(5.0, abs=2 * DT_S)  # 10 mm at 2 mm/s


@pytest.mark.parametrize("code", ["G2", "G3"])
def test_arc_is_traced_at_its_radius(code):
    # quarter circle of R5 about (x=10, z=-5), from (15, -5) to (10, -10)
    prog = f"G21 G18 G8 G94\nG0 X15 Z-5\n{code} X10 Z-10 R5 F60\nM2"
    cnc, t = run(prog)
    arc = t.where("arc")
    x, z = t.x_mm[arc], t.z_mm[arc]
    assert cnc.alarm is None
    ib = [b for b in check_program(prog).blocks if b.moves and b.moves[0].kind == "arc"][0]
    mv = ib.moves[0]
    r = np.hypot(x - mv.centre[0], z - mv.centre[1])
    assert np.max(np.abs(r - 5.0)) < 1e-9
    assert (x[-1], z[-1]) == (10.0, -10.0)
    assert seconds(arc) == pytest.approx(mv.length_mm, abs=2 * DT_S)   # 1 mm/s
    k = arc.nonzero()[0]
    half = (k.size // 2)
    s = (half + 1) * 1.0 * DT_S / mv.length_mm
    ref = arc_point(mv.start, mv.end, mv.centre, mv.clockwise, s)
    assert math.dist((x[half], z[half]), ref) < 1e-9


def test_g96_rpm_follows_one_over_diameter_and_clamps():
    # facing from D 120 to D 10 at 200 m/min, clamp 2500 rpm: reached below D 25.5 mm
    prog = "G21 G18 G7 G90\nG96 D2500 S200 M3\nG0 X120 Z0\nG95 G1 X10 F0.2\nM5\nM2"
    cnc, t = run(prog, spindle=SpindleSettings(accel_rpm_per_s=500.0, max_rpm=3000.0))
    feed = t.where("feed")
    d = 2.0 * t.x_mm[feed]
    want = np.minimum(surface_speed_rpm(200.0, d), 2500.0)
    # the command is computed from the diameter at the tick (second-order error < 1 um)
    assert np.allclose(t.command_rpm[feed], want, rtol=1e-5)
    assert t.command_rpm[feed].max() == pytest.approx(2500.0)
    assert np.any(d < 25.0) and np.all(t.command_rpm[feed][d < 25.0] == 2500.0)
    # the drive keeps up while the command rises slowly, then the clamp holds it
    assert t.rpm[feed][-1] == pytest.approx(2500.0)


def test_g96_updates_during_rapids_too():
    _, t = run("G21 G18 G8\nG96 D3000 S100 M3\nG0 X50 Z0\nG0 X10\nM2", spindle=FAST)
    rapid = t.where("rapid")
    want = np.minimum(surface_speed_rpm(100.0, 2 * t.x_mm[rapid]), 3000.0)   # D3000 clamp
    assert np.allclose(t.command_rpm[rapid], want)
    assert t.command_rpm[rapid].min() < 1600.0 < t.command_rpm[rapid].max()


def test_dwell_lasts_p_seconds():
    _, t = run("G21 G18 G8\nG97 S300 M3\nG4 P2.5\nM5\nM2", spindle=FAST)
    dwell = t.where("dwell")
    assert seconds(dwell) == pytest.approx(2.5, abs=DT_S / 2)
    assert np.all(t.rpm[dwell] == 300.0)   # the spindle keeps turning


def test_acceleration_limit_respected_and_at_speed_wait():
    accel = 800.0
    _, t = run("G21 G18 G8\nG97 S1600 M3\nG0 X10\nG97 S200\nG4 P1\nM5\nG4 P1\nM2",
               spindle=SpindleSettings(accel_rpm_per_s=accel, max_rpm=3000.0))
    step = np.abs(np.diff(np.concatenate([[0.0], t.rpm]))) / DT_S
    assert step.max() <= accel * (1 + 1e-9)
    assert step.max() >= accel * 0.999       # the ramps do run at the limit
    # M3 waited for the drive to come within 1 % of 1600 rpm: 1584 / 800 = 1.98 s
    assert seconds(t.where("spindle_wait")) == pytest.approx(1.98, abs=2 * DT_S)
    assert t.rpm[t.where("rapid")].min() >= 1600 * 0.99
    assert t.rpm[-1] == 0.0                  # M5, then 1 s dwell: 200 rpm gone in 0.25 s


def test_m4_turns_backwards():
    _, t = run("G21 G18 G8\nG97 S600 M4\nG4 P1\nM2", spindle=FAST)
    assert t.rpm[t.where("dwell")].max() == -600.0
    assert t.angle_rev[-1] < 0.0


def test_encoder_counts_match_the_angle():
    spec = EncoderSpec(lines=4096, count_offset=(1 << 32) - 100_000)   # wraps during the run
    cnc, t = run("G21 G18 G8\nG97 S1500 M3\nG4 P2\nM5\nM2", encoder=spec, chunk_ticks=7,
                 spindle=SpindleSettings(accel_rpm_per_s=3000.0, max_rpm=3000.0))
    assert np.array_equal(t.encoder_count,
                          ((np.floor(t.angle_rev * 16384).astype(np.int64) + spec.count_offset)
                           % (1 << 32)).astype(np.uint32))
    count, latch, serial = encode(spec, t.angle_rev)   # the per-tick reference simulator
    assert np.array_equal(t.encoder_count, count)
    assert np.array_equal(t.index_latch, latch)
    assert np.array_equal(t.index_serial, serial)
    assert int(t.index_serial[-1]) == math.floor(t.angle_rev[-1])
    assert t.encoder_count.dtype == np.uint32 and np.any(t.encoder_count < 100_000)


def test_encoder_faults_pass_through():
    spec = EncoderSpec(lines=1024, drop_index_revs=(3,), shift_index=((5, 7),))
    _, t = run("G21 G18 G8\nG97 S3000 M3\nG4 P0.5\nM2", encoder=spec, spindle=FAST)
    count, latch, serial = encode(spec, t.angle_rev)
    assert np.array_equal(t.index_latch, latch) and np.array_equal(t.index_serial, serial)


def test_machine_encoder_is_counts_x4():
    assert encoder_spec_for(MachineConfig()).lines == 1024


HANDSHAKE = """G21 G18 G8
G97 S600 M3
#<_pz_op> = 0
#<_pz_op> = [#<_pz_op> + 1]
M68 E0 Q#<_pz_op>
M66 P0 L3 Q{timeout}
o<w> if [#5399 LT 0]
  (ABORT, actuator op #<_pz_op> on line 42 not done)
o<w> endif
G0 X5
M5
M2
"""


@pytest.mark.parametrize("chunk_ticks", [5, 25, 50])
def test_handshake_waits_for_the_actuator_and_resumes_within_a_chunk(chunk_ticks):
    act = DelayedActuator(0.5)
    cnc, t = run(HANDSHAKE.format(timeout=10), actuator=act, spindle=FAST,
                 chunk_ticks=chunk_ticks)
    assert cnc.alarm is None and cnc.finished
    kinds = [e.kind for e in cnc.events]
    assert kinds[:3] == ["sync", "wait", "wait_done"]
    wait = t.where("wait")
    assert np.all(t.rpm[wait] == 600.0)                      # the spindle keeps turning
    resumed = t.time_s[wait][-1]
    done = act.done_at_s[1]
    # the op was seen at the chunk start after its publication, done 0.5 s later, and the CNC
    # resumes at the first chunk start after that
    assert done <= resumed <= done + chunk_ticks * DT_S + 1e-9
    assert seconds(wait) == pytest.approx(0.5, abs=chunk_ticks * DT_S + DT_S)
    assert t.sync_index[-1] == 1 and t.x_mm[-1] == 5.0


def test_handshake_with_a_done_flag():
    flag = DoneFlag(done=False)
    cnc = MockCnc(HANDSHAKE.format(timeout=10), dt_s=DT_S, actuator=flag, spindle=FAST)
    cnc.advance(1000)
    assert cnc.advance(50).state[-1] == MOTION_STATES.index("wait")
    flag.done = True
    t = cnc.advance(50)
    assert t.state[0] != MOTION_STATES.index("wait")        # resumed at the chunk start
    assert cnc.run().x_mm[-1] == 5.0 and cnc.alarm is None


def test_timeout_sets_5399_and_raises_the_alarm_with_the_source_line():
    cnc, t = run(HANDSHAKE.format(timeout=0.3), actuator=DelayedActuator(math.inf),
                 spindle=FAST)
    assert cnc.finished and cnc.alarm is not None
    assert cnc.alarm.code == "E_ABORT"
    assert cnc.alarm.source_line == 42 and cnc.alarm.line == 8
    assert "op 1.000000 on line 42" in cnc.alarm.message
    assert seconds(t.where("wait")) == pytest.approx(0.3, abs=DT_S)
    assert [e.kind for e in cnc.events][-2:] == ["wait_timeout", "alarm"]
    assert cnc.alarm.time_s == pytest.approx(t.time_s[t.where("wait")][-1], abs=DT_S)
    assert t.x_mm[-1] == 0.0                                 # the G0 X5 never ran
    assert np.all(t.command_rpm[t.where("alarm")] == 0.0)    # the spindle is stopped


def test_timeout_without_abort_goes_on_with_5399_negative():
    prog = ("G21 G18 G8\nM68 E0 Q1\nM66 P0 L3 Q0.1\n"
            "o1 if [#5399 EQ -1]\nG0 X7\no1 else\nG0 X3\no1 endif\nM2")
    cnc, t = run(prog, actuator=DelayedActuator(math.inf))
    assert cnc.alarm is None and t.x_mm[-1] == 7.0
    cnc, t = run(prog)                                       # no actuator: done at once
    assert t.x_mm[-1] == 3.0 and not np.any(t.where("wait"))


def expanded(name, machine=None):
    path = ROOT / "examples" / name
    return expand_program(path.read_text(), filename=str(path), machine=machine)


@pytest.mark.parametrize("name", ["elliptical-disk.ngc", "precision-diameter.ngc"])
def test_expanded_examples_run_end_to_end(name):
    exp = expanded(name)
    act = DelayedActuator(0.3)
    cnc, t = run(exp.program_text, filename=name, actuator=act, chunk_ticks=25)
    assert cnc.alarm is None and cnc.finished, cnc.alarm and cnc.alarm.format()
    assert not cnc.diagnostics.has_errors
    syncs = [e.value for e in cnc.events if e.kind == "sync"]
    assert syncs == [op.sync_index for op in exp.job.ops]
    assert np.all(np.diff(t.sync_index) >= 0) and t.sync_index[-1] == len(exp.job.ops)
    assert [e.kind for e in cnc.events].count("wait_timeout") == 0
    assert (t.x_mm[-1], t.z_mm[-1]) == exp.check.blocks[-1].position
    assert t.rpm[-1] < t.rpm.max()                           # M5 before M2: running down


def test_elliptical_disk_feed_runs_at_0p05_mm_per_rev():
    _, t = run(expanded("elliptical-disk.ngc").program_text, actuator=DelayedActuator(0.3))
    feed = t.where("feed")
    assert np.allclose(t.speed_mm_per_s[feed], 0.05 * 1280 / 60, rtol=1e-9)
    assert seconds(feed) == pytest.approx(3.4 / (0.05 * 1280 / 60), abs=2 * DT_S)


def test_precision_diameter_halves_the_speed_for_the_dwell():
    _, t = run(expanded("precision-diameter.ngc").program_text, actuator=DelayedActuator(0.3))
    dwell = t.where("dwell")
    assert seconds(dwell) == pytest.approx(10.0, abs=DT_S)
    rpm_115 = surface_speed_rpm(240.0, 115.0)
    assert t.command_rpm[dwell][-1] == pytest.approx(round(rpm_115 / 2))   # G97 S332


def test_fanuc_program_handshakes_through_plc_variables():
    m = load_config("machines", "fanuc-lathe", MachineConfig)
    exp = expanded("fanuc-elliptical-disk.nc", machine=m)
    cnc, t = run(exp.program_text, machine=m, actuator=DelayedActuator(0.3))
    assert cnc.alarm is None and cnc.finished
    assert [e.value for e in cnc.events if e.kind == "sync"] == list(range(1, 8))
    cnc, t = run(exp.program_text, machine=m, actuator=DelayedActuator([0.2, 0.2, math.inf]))
    a = cnc.alarm
    assert a is not None and a.code == "E_ALARM" and a.source_line == 17
    # #3001 counts virtual milliseconds: the alarm comes 10 s (plus a 50 ms poll) after the wait
    start = [e.time_s for e in cnc.events if e.kind == "sync"][-1]
    assert a.time_s - start == pytest.approx(10.05, abs=0.06)


def test_look_ahead_gives_the_same_ticks():
    prog = expanded("precision-diameter.ngc").program_text
    _, a = run(prog, actuator=DelayedActuator(0.3), chunk_ticks=20)
    _, b = run(prog, actuator=DelayedActuator(0.3), chunk_ticks=20,
               settings=CncSettings(lookahead_ticks=0))
    assert len(a) == len(b)
    for name in ("state", "line", "sync_index", "done", "index_serial"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert np.max(np.abs(a.x_mm - b.x_mm)) < 1e-6
    assert np.max(np.abs(a.angle_rev - b.angle_rev)) < 1e-5


def test_load_sag_slows_a_feed_per_rev_cut():
    sag = SpindleSettings(accel_rpm_per_s=1e6, max_rpm=6000.0, sag_rpm_per_n_m=10.0)
    cnc = MockCnc("G21 G18 G8\nG97 S600 M3\nG0 X20 Z0\nG95 G1 Z-1 F0.1\nM2", dt_s=DT_S,
                  spindle=sag)
    parts = []
    while not cnc.finished:
        parts.append(cnc.advance(50, torque_n_m=np.full(50, 6.0)))   # 60 rpm sag
    t = CncTrace.concat(parts)
    feed = t.where("feed")
    assert np.allclose(t.rpm[feed], 540.0)
    assert seconds(feed) == pytest.approx(1.0 / (0.1 * 540 / 60), abs=2 * DT_S)


def test_drip_fed_program_starves_until_lines_arrive():
    lines = "G21 G18 G8\nG0 X10\nG4 P0.1\nG0 X20\nM2".split("\n")
    arrived = []

    def feed():
        while arrived or lines:
            while not arrived:
                yield ""  # pragma: no cover - lines_ready guards this
            yield arrived.pop(0)

    cnc = MockCnc(feed(), dt_s=DT_S, lines_ready=lambda: bool(arrived) or not lines)
    t = cnc.advance(100)
    assert np.all(t.where("starved"))
    arrived.extend(lines[:3])
    del lines[:3]
    t = cnc.advance(2000)
    assert t.where("rapid").any() and t.where("dwell").any() and t.where("starved")[-1]
    arrived.extend(lines)
    lines.clear()
    t = cnc.run()
    assert cnc.finished and t.x_mm[-1] == 20.0


def test_soft_limit_alarm_before_the_move():
    cnc, t = run("G21 G18 G8\nG0 X10\nG0 X80\nM2",
                 settings=CncSettings(x_limits_mm=(-1.0, 50.0)))
    assert cnc.alarm.code == "E_SOFT_LIMIT" and cnc.alarm.line == 3
    assert t.x_mm.max() == 10.0


def test_feed_per_rev_with_the_spindle_off_is_an_alarm():
    # An S word, no M3: the program is valid (as rs274 reads it; without S it is refused,
    # E_NO_SPINDLE_SPEED), but a stopped spindle never feeds per revolution.
    cnc, _ = run("G21 G18 G8\nS500\nG95 G1 Z-1 F0.1\nM2")
    assert cnc.alarm.code == "E_SPINDLE_STOPPED" and cnc.alarm.line == 3


def test_trace_is_consistent():
    _, t = run("G21 G18 G8\nG97 S600 M3\nG0 X5\nG4 P0.01\nM2", spindle=FAST, chunk_ticks=3)
    assert np.allclose(np.diff(t.time_s), DT_S)
    assert t.time_s[0] == pytest.approx(DT_S)
    assert set(np.unique(t.line)) <= {2, 3, 4, 5}
    assert t.where("ended")[-1]


def test_position_and_sync_index_are_those_of_the_ticks_served():
    # the look-ahead computes the whole rapid at once; the properties follow the ticks served
    cnc = MockCnc("G21 G18 G8 G94\nG0 X50\nM68 E0 Q3\nG0 X0\nM2", dt_s=DT_S)
    assert cnc.position_mm == (0.0, 0.0)
    t = cnc.advance(100)
    assert cnc.position_mm == (t.x_mm[-1], t.z_mm[-1]) and 0.0 < t.x_mm[-1] < 50.0
    assert cnc.sync_index == 0
    t = cnc.advance(int(50.0 / (MachineConfig().motion.rapid_mm_per_min / 60.0) / DT_S))
    assert cnc.sync_index == 3 and t.x_mm.max() == 50.0                 # X50 reached, then
    assert cnc.position_mm == (t.x_mm[-1], t.z_mm[-1]) and t.x_mm[-1] < 50.0   # on the way back


def test_sixty_second_program_runs_every_tick():
    # G96 facing and turning at feed per rev for 60 s of virtual time (300,000 ticks at 5 kHz);
    # its speed is bench/bench_components.py's, not a unit test's business
    prog = ("G21 G18 G8 G90\nG96 D2500 S200 M3\nG0 X60 Z1\nG95 G1 Z0 F0.1\nG1 X5 F0.02\n"
            "G0 Z1\nG0 X60\nG1 Z-10 F0.05\nG0 X70\nM5\nM2")
    cnc = MockCnc(prog, dt_s=DT_S, actuator=DelayedActuator(0.1))
    t = cnc.run(chunk_ticks=50, max_time_s=60.0)   # 10 ms chunks: 6000 actuator queries
    assert len(t) == 300_000
    assert t.time_s[-1] == pytest.approx(60.0, abs=DT_S)
