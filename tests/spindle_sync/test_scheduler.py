"""Spindle-phase scheduling: ActuatorJob -> PhaseSchedule, feasibility on the source lines."""

import dataclasses
import math

import pytest

from actuator_rt.actuator_config import ActuatorConfig
from actuator_rt.schedule import Offset, ProfileOff, ProfileOn, Retract, Wait
from gcode_ext.check import check_program
from gcode_ext.machine import MachineConfig, SpindleConfig
from spindle_sync.config import load_config
from spindle_sync.scheduler import retract_rate_um_per_s, schedule_job

LATHE = load_config("actuators", "lathe", ActuatorConfig)
FAST = MachineConfig(spindle=SpindleConfig(max_rpm=20000.0))

# thesis Table 5.1: D mm -> f Hz of a 2-lobe ellipse at 360 m/min
TABLE_5_1 = [(114.3, 33.4), (101.6, 37.6), (88.9, 43.0), (76.2, 50.1), (63.5, 60.1),
             (50.8, 75.2), (38.1, 100.3), (25.4, 150.4), (12.7, 300.8), (6.35, 601.5)]


def _job(text, machine=None, strict=True):
    r = check_program(text, filename="p.ngc", machine=machine)
    if strict:
        assert r.ok, [d.format() for d in r.diagnostics.items]
    return r.job


def _ellipse(diameter_mm, speed="G96 S360", pp=30):
    return f"""G21 G18 G7 G90
G97 S1000 M3
G0 X{diameter_mm + 4} Z1
G0 X{diameter_mm} Z0.5
{speed}
G95 F0.05
M150 P0 Q1
M154 P{pp} Q2 R0 K1
G1 Z-1
M155 K1
M151 P15
G0 X{diameter_mm + 6}
M5
M2
"""


def test_each_op_becomes_its_player_op_with_start_condition_and_phase():
    job = _job(_ellipse(100.0, "G97 S1280").replace("M151 P15", "M159 Q5\nM151 P15"))
    s = schedule_job(job, LATHE)
    assert s.ok
    assert [type(o) for o in s.schedule.ops] == [Offset, ProfileOn, ProfileOff, Wait, Retract]
    prof = s.ops[1]
    assert prof.start == "sync+index" and s.schedule.ops[1].align_index
    assert all(o.start == "sync" for o in s.ops if o.kind != "profile")
    assert prof.freq_hz == pytest.approx(2 * 1280 / 60, abs=1e-9)     # 42.67 Hz (Sec 5.2)
    assert prof.ramp_revs == 1.0 and prof.ramp_s == pytest.approx(60 / 1280)
    assert [o.sync_index for o in s.schedule.ops] == [1, 2, 3, 4, 5]
    assert s.schedule.ops[4].rate_um_per_s == pytest.approx(retract_rate_um_per_s(LATHE))


def test_latency_lead_moves_the_played_phase_by_the_loop_lag():
    job = _job(_ellipse(100.0, "G97 S1280"))
    lag_rad = 0.3                                  # a loop lagging 0.3 rad at the profile frequency
    s = schedule_job(job, LATHE, loop_response=lambda f: complex(math.cos(-lag_rad), math.sin(-lag_rad)))
    prof = s.ops[1]
    assert prof.lead_deg == pytest.approx(math.degrees(lag_rad) / 2)
    assert prof.lead_s == pytest.approx(lag_rad / (2 * math.pi * prof.freq_hz))
    assert s.schedule.ops[1].phase_deg == pytest.approx(-prof.lead_deg)
    assert prof.phase_deg == 0.0                   # what the program asked for is kept


@pytest.mark.parametrize("diameter_mm, freq_hz", TABLE_5_1)
def test_table_5_1_frequencies_and_every_infeasible_one_is_a_diagnostic(diameter_mm, freq_hz):
    job = _job(_ellipse(diameter_mm), FAST)
    s = schedule_job(job, LATHE, bandwidth_hz=300.0)
    prof = next(o for o in s.ops if o.kind == "profile")
    assert prof.freq_hz == pytest.approx(freq_hz, abs=0.1)
    # the amplifier gives the 30 um ellipse up to 72.1 Hz (docs/feasibility.md)
    feasible = prof.freq_hz <= 72.1
    assert s.ok == feasible
    errors = [d for d in s.diagnostics.items if d.severity == "error"]
    if not feasible:
        assert errors and all(d.span.line == 8 for d in errors)
        cur = next(d for d in errors if d.code == "E_CURRENT")
        assert f"{prof.freq_hz:.1f} Hz" in cur.message and "way out" in cur.message
        assert "diameter >=" in cur.message          # G96: the smallest feasible diameter
    else:
        assert not errors


def test_m152_reduction_halves_the_frequency_in_force():
    text = _ellipse(100.0, "G97 S1280").replace("M154", "M152 P50\nM154")
    s = schedule_job(_job(text), LATHE)
    prof = next(o for o in s.ops if o.kind == "profile")
    assert prof.rpm == pytest.approx(640.0) and prof.freq_hz == pytest.approx(2 * 640 / 60)
    assert all(o.schedule_index is None for o in s.ops if o.kind == "speed_reduction")


def test_profile_out_of_stroke_about_its_offset_names_the_way_out():
    text = _ellipse(100.0, "G97 S1280").replace("M150 P0 Q1", "M150 P-10 Q1")
    s = schedule_job(_job(text, strict=False), LATHE)
    assert not s.ok
    d = next(d for d in s.diagnostics.items if d.code == "E_STROKE")
    assert d.span.line == 8 and "-25 .. 5 um" in d.message and "move the offset" in d.message


def test_ramp_without_spindle_never_ends():
    text = "G21 G18 G7\nG0 X50 Z1\nM150 P-5 Q2\nM2\n"
    # the checker says so too (E_OP_SPINDLE_OFF); the scheduler must not rely on it
    s = schedule_job(_job(text, strict=False), LATHE)
    assert [d.code for d in s.diagnostics.items] == ["E_SPINDLE_OFF"]
    assert s.diagnostics.items[0].span.line == 3


def test_a_profile_whose_crests_the_hysteresis_clips_is_a_warning_on_its_line():
    """30 um p-p on the lathe needs +-520 V with the Bouc-Wen stage on: the program runs, with a
    warning (the bundled lathe keeps the stage off and gets none)."""
    assert not [d for d in schedule_job(_job(_ellipse(114.3)), LATHE).diagnostics.items
                if d.code == "W_HYSTERESIS"]
    bouc_wen = dataclasses.replace(LATHE, hysteresis=dataclasses.replace(LATHE.hysteresis, enabled=True))
    res = schedule_job(_job(_ellipse(114.3)), bouc_wen)
    assert res.ok
    warn = [d for d in res.diagnostics.items if d.code == "W_HYSTERESIS"]
    assert len(warn) == 1 and warn[0].severity == "warning" and warn[0].span.line == 8
    assert "520 V" in warn[0].message and "28.6 um p-p" in warn[0].message
    small = schedule_job(_job(_ellipse(114.3, pp=20)), bouc_wen)
    assert not [d for d in small.diagnostics.items if d.code == "W_HYSTERESIS"]


# ---- M156: a profile file (issue 15) ---------------------------------------------------------

_M156 = """G21 G18 G7 G90
G97 S1000 M3
G0 X60 Z1
M150 P{offset} Q1
M156 P4 K1
G1 Z-5 F100
M155 K1
M151 P15
M5
M2
"""


def _m156_job(tmp_path, offset=0.0, text=None):
    prog = tmp_path / "cam.ngc"
    prog.write_text(text or _M156.format(offset=offset))
    r = check_program(prog.read_text(), filename=str(prog))
    assert r.ok, r.diagnostics.format()
    return r.job


def test_m156_schedules_the_files_series_and_checks_its_stroke(tmp_path):
    from actuator_rt.schedule import TableOn
    from spindle_sync.profile_files import load_profile
    (tmp_path / "profiles").mkdir()
    path = tmp_path / "profiles" / "4.toml"
    path.write_text("[[harmonic]]\nlobes = 3\namplitude_pp_um = 10.0\n"
                    "[[harmonic]]\nlobes = 2\namplitude_pp_um = 6.0\nphase_deg = 45.0\n")
    s = schedule_job(_m156_job(tmp_path, offset=-4.0), LATHE)
    table = [op for op in s.schedule.ops if isinstance(op, TableOn)]
    assert len(table) == 1 and table[0].series == load_profile(path).series
    assert table[0].align_index and table[0].ramp_revs == 1.0
    sop = next(o for o in s.ops if o.kind == "profile_table")
    assert sop.start == "sync+index" and all(c.ok for c in sop.checks)
    lo, hi = load_profile(path).series.depth_range_um()
    assert sop.pp_um == pytest.approx(hi - lo) and 14.0 < hi - lo < 16.0
    # until its slew/current/tracking are checked, an M156 is not cut
    assert s.diagnostics.codes() == ["E_PROFILE_UNCHECKED"] and not s.ok
    assert s.diagnostics.items[0].span.line == 5


def test_m156_beyond_the_stroke_is_an_error_on_its_line_with_numbers(tmp_path):
    (tmp_path / "profiles").mkdir()
    (tmp_path / "profiles" / "4.csv").write_text(
        "angle_deg,depth_um\n" + "\n".join(f"{a},{v}" for a, v in zip(range(0, 360, 90), (8, 0, -8, 0))))
    s = schedule_job(_m156_job(tmp_path, offset=12.0), LATHE)
    strokes = [d for d in s.diagnostics.items if d.code == "E_STROKE"]
    assert len(strokes) == 1 and strokes[0].span.line == 5
    msg = strokes[0].message
    assert "M156 P4 at its deepest (8.00 um about the offset 12 um)" in msg and "20 um" in msg
    assert "run it about an M150 offset within -8.90 .. 8.90 um" in msg


def test_m156_missing_or_malformed_profile_is_one_config_error(tmp_path):
    from spindle_sync.config import ConfigError
    job = _m156_job(tmp_path)
    with pytest.raises(ConfigError, match=r"cam.ngc:5:1: M156 P4: no 4.toml or 4.csv in .*profiles$"):
        schedule_job(job, LATHE)
    (tmp_path / "profiles").mkdir()
    (tmp_path / "profiles" / "4.toml").write_text("[[harmonic]]\nlobes = 3\n")
    with pytest.raises(ConfigError, match=r"4.toml: key 'harmonic\[0\].amplitude_pp_um': missing"):
        schedule_job(job, LATHE)
    other = tmp_path / "shared"
    other.mkdir()
    (other / "4.toml").write_text("depth_um = [0, 1, 0, -1]\n")
    (tmp_path / "profiles" / "4.toml").unlink()
    assert any(o.kind == "profile_table" for o in schedule_job(job, LATHE, profile_dirs=[other]).ops)
