"""Spindle-phase scheduling: ActuatorJob -> PhaseSchedule, feasibility on the source lines."""

import dataclasses
import math

import pytest

from actuator_rt.actuator_config import ActuatorConfig, ControllerConfig
from actuator_rt.setup import LAWS, setup_for
from actuator_rt.schedule import Offset, ProfileOff, ProfileOn, Retract, Wait
from gcode_ext.check import check_program
from gcode_ext.machine import MachineConfig, SpindleConfig
from spindle_sync.config import load_config
from spindle_sync.scheduler import profile_freqs_hz, retract_rate_um_per_s, schedule_job

LATHE = load_config("actuators", "lathe", ActuatorConfig)
TARGETS = load_config("controllers", "lathe", ControllerConfig)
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


def _loop(law, job):
    """The loop prepare() sets up for a job: its law, made for the job's first profile."""
    freqs = profile_freqs_hz(job)
    return setup_for(LATHE, TARGETS, law, encoder_counts_per_rev=16384).for_profile(
        freqs[0] if freqs else None)


@pytest.mark.parametrize("law", LAWS)
def test_the_schedule_plays_the_program_whatever_the_law(law):
    """No lead, no scaling: the loop's feedforward makes up the lag and gain, so the schedule
    (and what the repetitive feedforward learns) is the program's own P and R."""
    job = _job(_ellipse(100.0, "G97 S1280").replace("R0", "R100"))
    s = schedule_job(job, LATHE, loop=_loop(law, job))
    assert s.ok
    on = s.schedule.ops[1]
    assert on.amplitude_pp_um == 30.0 and on.phase_deg == pytest.approx(100.0 % 180.0)
    prof = s.ops[1]
    assert prof.phase_deg == 100.0
    assert prof.predicted_error_pp_um == pytest.approx(0.177 if law == "rst" else 0.018, abs=0.002)
    assert prof.as_dict()["predicted_error_pp_um"] == prof.predicted_error_pp_um
    # without a loop: no prediction
    assert math.isnan(schedule_job(job, LATHE).ops[1].predicted_error_pp_um)


@pytest.mark.parametrize("diameter_mm, freq_hz", TABLE_5_1)
def test_table_5_1_frequencies_and_every_infeasible_one_is_a_diagnostic(diameter_mm, freq_hz):
    job = _job(_ellipse(diameter_mm), FAST)
    s = schedule_job(job, LATHE, loop=_loop("rst+zpetc", job))
    prof = next(o for o in s.ops if o.kind == "profile")
    assert prof.freq_hz == pytest.approx(freq_hz, abs=0.1)
    # the current the rst+zpetc loop commands for the 30 um ellipse stays within 0.85 of the
    # amplifier's up to 62.4 Hz (docs/feasibility.md)
    feasible = prof.freq_hz <= 62.4
    assert s.ok == feasible
    errors = [d for d in s.diagnostics.items if d.severity == "error"]
    if not feasible:
        assert errors and all(d.span.line == 8 for d in errors)
        cur = next(d for d in errors if d.code == "E_CURRENT")
        assert f"{prof.freq_hz:.1f} Hz" in cur.message and "way out" in cur.message
        assert "diameter >= 61.3 mm" in cur.message     # G96: the smallest feasible diameter
    else:
        assert not errors


def test_a_profile_the_loop_cannot_follow_is_an_error_on_its_line_with_the_law_that_can():
    job = _job(_ellipse(63.5), FAST)                      # 1805 rpm, 60.2 Hz
    s = schedule_job(job, LATHE, loop=_loop("rst", job))
    assert not s.ok
    (d,) = [d for d in s.diagnostics.items if d.severity == "error"]
    assert d.code == "E_TRACKING" and d.span.line == 8 and d.source_line.startswith("M154")
    assert "predicted to be cut 0.36 um p-p out of form" in d.message
    assert "use the rst+zpetc law (--law rst+zpetc)" in d.message
    assert schedule_job(job, LATHE, loop=_loop("rst+zpetc", job)).ok


def test_the_loop_is_made_for_the_first_profile_and_later_ones_are_checked_on_it():
    """rst's lag preview is made for the first profile's frequency; a second profile at another
    speed gets that preview, and its prediction (and way out) says so."""
    text = _ellipse(100.0, "G97 S1280").replace("M151 P15", "G97 S1700\nM154 P30 Q2 K1\nG1 Z-2\n"
                                                            "M155 K1\nM151 P15")
    job = _job(text)
    assert profile_freqs_hz(job) == pytest.approx([2 * 1280 / 60, 2 * 1700 / 60])
    loop = _loop("rst", job)
    assert loop.profile_hz == pytest.approx(2 * 1280 / 60)
    s = schedule_job(job, LATHE, loop=loop)
    first, second = [o for o in s.ops if o.kind == "profile"]
    own = _loop("rst", _job(_ellipse(100.0, "G97 S1700")))
    f2 = 2 * 1700 / 60
    assert second.predicted_error_pp_um == pytest.approx(abs(1 - loop.response(f2)) * 30.0, rel=1e-9)
    # made for 42.67 Hz, the preview is still within 0.1 % at 56.67 Hz: the RST loop's group
    # delay is flat; what is left is the loop's gain, 1.1 % of 30 um
    assert own.profile_hz == pytest.approx(f2) and own.preview_ticks == loop.preview_ticks
    assert second.predicted_error_pp_um == pytest.approx(abs(1 - own.response(f2)) * 30.0, rel=1e-3)
    assert first.predicted_error_pp_um < 0.25 < second.predicted_error_pp_um
    errors = [d for d in s.diagnostics.items if d.severity == "error"]
    assert errors and all(d.span.line == 12 and d.code == "E_TRACKING" for d in errors)


def test_the_retract_keeps_the_current_its_loop_commands_within_the_margin():
    """M151 at the fastest rate whose command, through the loop's feedforward, keeps the peak
    current within 0.9 of the amplifier's: a ZPETC's burst at the corner costs 2.4x."""
    from actuator_rt.envelope import AmplifierEnvelope
    env = AmplifierEnvelope.from_config(LATHE)
    c_max = env.capacitance_f(env.voltage_max_v)
    job = _job(_ellipse(100.0, "G97 S1280"))
    for law in LAWS:
        loop = _loop(law, job)
        rate = schedule_job(job, LATHE, loop=loop).schedule.ops[3].rate_um_per_s
        assert rate == pytest.approx(retract_rate_um_per_s(LATHE, loop))
        assert c_max * rate * loop.command_step_peak_v_per_um == pytest.approx(0.9 * 0.15)
    assert retract_rate_um_per_s(LATHE, _loop("rst+zpetc", job)) < 0.45 * retract_rate_um_per_s(LATHE)


# the profile still cutting in a dwell when M151 cancels it (i11b's plunge-and-dwell program)
DWELL_THEN_RETRACT = """G21 G18 G7 G90 G40 G80
G97 S1280 M3
G0 X104 Z-1.2
M150 P-15
G0 X100.4
G95 G1 X100 F0.05
G0 X100.2
M150 P0 Q1
M154 P30 Q2 R0 K1
G1 X100 F0.01
G4 P5
M151 P15
M159 Q10
G0 X110
G0 Z10
M5
M2
"""


def test_a_retract_that_cancels_a_profile_outruns_it_and_leaves_no_mark():
    """The 30 um ellipse at 42.67 Hz withdraws the tool at up to pi f pp = 4,021 um/s itself; a
    retract at the ZPETC's current-safe 2,225 um/s stayed behind it and cut an 8.4 um mark into
    the dwell's ellipse.  It now withdraws at least at the drive's quasi-static rate and 25 %
    faster than the profile."""
    from spindle_sync.dryrun import DryRunOptions, run_dry
    from spindle_sync.material_config import MaterialConfig
    from spindle_sync.metrics import compute_metrics
    from spindle_sync.prepare import prepare
    job = _job(DWELL_THEN_RETRACT)
    loop = _loop("rst+zpetc", job)
    retract = next(o for o in schedule_job(job, LATHE, loop=loop).schedule.ops
                   if isinstance(o, Retract))
    outrun = 1.25 * math.pi * (2 * 1280 / 60) * 30.0
    assert retract.rate_um_per_s == pytest.approx(max(retract_rate_um_per_s(LATHE), outrun))
    assert retract_rate_um_per_s(LATHE, loop) < math.pi * (2 * 1280 / 60) * 30.0
    prep = prepare(DWELL_THEN_RETRACT, filename="p.ngc")
    doc = compute_metrics(run_dry(prep, DryRunOptions(
        material=load_config("materials", "12l14", MaterialConfig))))[0]
    (op,) = [o for o in doc["ops"] if o["kind"] == "retract"]
    assert op["mark_depth_um"] < 0.05
    # without a profile the retract keeps the loop's current-safe rate
    plain = _job(_ellipse(100.0, "G97 S1280"))
    assert schedule_job(plain, LATHE, loop=loop).schedule.ops[3].rate_um_per_s == pytest.approx(
        retract_rate_um_per_s(LATHE, loop))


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
    assert [c.name for c in sop.checks] == ["position", "position", "slew", "current"]
    assert s.ok and s.diagnostics.codes() == []
    assert sop.lobes == 3 and sop.freq_hz == pytest.approx(50.0)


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


def test_a_table_along_z_is_refused_on_a_host_without_z(tmp_path):
    """The live tick and the LinuxCNC component give the loop no Z yet: a table that varies
    along Z would cut its Z = 0 section everywhere, so it is an error there; a table constant
    in Z runs."""
    (tmp_path / "profiles").mkdir()
    (tmp_path / "profiles" / "4.toml").write_text(
        "[[station]]\nz_mm = -5.0\ndepth_um = [0, 4, 0, -4]\n"
        "[[station]]\nz_mm = 0.0\ndepth_um = [0, 1, 0, -1]\n")
    job = _m156_job(tmp_path)
    assert schedule_job(job, LATHE).ok
    s = schedule_job(job, LATHE, z_input=False)
    assert s.diagnostics.codes() == ["E_PROFILE_Z"] and s.diagnostics.items[0].span.line == 5
    assert "M156 P4 varies along Z (-5 .. 0 mm, 2 stations)" in s.diagnostics.items[0].message
    (tmp_path / "profiles" / "4.toml").write_text("depth_um = [0, 4, 0, -4]\n")
    assert schedule_job(job, LATHE, z_input=False).ok


def test_a_retract_that_cancels_a_table_outruns_its_own_peak_rate(tmp_path):
    from actuator_rt.schedule import Retract
    (tmp_path / "profiles").mkdir()
    (tmp_path / "profiles" / "4.toml").write_text(
        "[[harmonic]]\nlobes = 3\namplitude_pp_um = 16.0\n"
        "[[harmonic]]\nlobes = 2\namplitude_pp_um = 10.0\nphase_deg = 30.0\n")
    text = _M156.format(offset=0.0).replace("M155 K1\n", "").replace("S1000", "S2000")
    s = schedule_job(_m156_job(tmp_path, text=text), LATHE)
    table = next(o for o in s.ops if o.kind == "profile_table")
    peak = next(c for c in table.checks if c.name == "slew").value
    rate = next(op for op in s.schedule.ops if isinstance(op, Retract)).rate_um_per_s
    assert 4000.0 < peak and rate == pytest.approx(min(1.25 * peak, LATHE.stroke.slew_limit_um_per_s))
