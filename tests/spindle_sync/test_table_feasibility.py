"""spindle_sync.table_feasibility: a profile table checked over its whole spectrum."""

import numpy as np
import pytest

from actuator_rt.actuator_config import ActuatorConfig, ControllerConfig
from actuator_rt.envelope import AmplifierEnvelope
from actuator_rt.profile_series import series_from_harmonics, series_from_table
from actuator_rt.setup import LAWS, setup_for
from gcode_ext.check import check_program
from spindle_sync.config import load_config
from spindle_sync.feasibility import check_profile
from spindle_sync.scheduler import schedule_job
from spindle_sync.table_feasibility import TableSpectrum, check_table

LATHE = load_config("actuators", "lathe", ActuatorConfig)
TARGETS = load_config("controllers", "lathe", ControllerConfig)


def _loop(law, freq_hz):
    return setup_for(LATHE, TARGETS, law, encoder_counts_per_rev=16384).for_profile(freq_hz)


@pytest.mark.parametrize("law", LAWS)
def test_a_one_harmonic_table_is_checked_as_its_m154(law):
    """The same ellipse as M154 and as a table: the same slew, current and predicted form."""
    loop = _loop(law, 2 * 1500.0 / 60.0)
    m154 = check_profile(LATHE, 1500.0, 20.0, 2, 0.0, loop=loop, way_outs=False)
    table = check_table(LATHE, series_from_harmonics([(2, 20.0, 30.0)]), 1500.0, loop=loop,
                        way_outs=False)
    for name in ("slew", "current", "tracking"):
        assert table.check(name).value == pytest.approx(m154.check(name).value, rel=1e-3), name
    assert table.freq_hz == pytest.approx(50.0) and table.dominant_harmonic == 2


def test_current_is_the_peak_of_the_shapes_derivative_not_a_sum_of_harmonics():
    """Quasi-static: I = C max |dd/dt| / gain, against a finite difference of the C player's
    own evaluation; two harmonics whose steepest points do not meet need less than the sum."""
    cam = series_from_harmonics([(3, 10.0, 0.0), (2, 6.0, 0.0)])
    rpm = 2000.0
    got = check_table(LATHE, cam, rpm, way_outs=False)
    env = AmplifierEnvelope.from_config(LATHE)
    theta = np.arange(200_000) / 200_000
    d = cam.evaluate(theta, 0.0)
    rate = np.max(np.abs(np.gradient(d, theta[1] - theta[0]))) * rpm / 60.0       # um/s
    assert got.check("slew").value == pytest.approx(rate, rel=1e-4)
    c_f = env.capacitance_f(0.0)
    assert got.check("current").value == pytest.approx(c_f * rate / env.um_per_v(), rel=1e-4)
    apart = sum(check_table(LATHE, series_from_harmonics([h]), rpm, way_outs=False)
                .check("current").value for h in [(3, 10.0, 0.0), (2, 6.0, 0.0)])
    assert got.check("current").value < 0.97 * apart


def test_the_predicted_form_error_sums_the_harmonics_with_their_phases():
    """Each harmonic's error (1 - T) C_k, summed as a waveform, at the worst Z station."""
    loop = _loop("rst", 3 * 2000.0 / 60.0)
    barrel = series_from_table([0.0, -10.0][::-1], [[0, 6, 0, -6] * 3, [0, 2, 0, -2] * 3])
    got = check_table(LATHE, barrel, 2000.0, loop=loop, way_outs=False)
    sp = TableSpectrum(barrel)
    f = sp.k * 2000.0 / 60.0
    tool, _ = loop.tracking(f, design_hz=np.full(f.shape, sp.dominant_harmonic * 2000.0 / 60.0))
    theta = np.arange(3600) / 3600
    # the station with the larger ovality (Z = -10) is the worst
    c = sp.coef[int(np.argmin(np.abs(sp.z_mm + 10.0)))]
    err = np.real(((1.0 - tool) * c)[None, :] @ np.exp(2j * np.pi * np.outer(sp.k, theta)))[0]
    assert got.check("tracking").value == pytest.approx(np.ptp(err), rel=1e-6)
    assert " deg, Z -10 mm; most of it" in got.check("tracking").message
    assert "harmonic 3 at 100.0 Hz" in got.check("tracking").message


_PROGRAM = """G21 G18 G7 G90
G97 S{rpm} M3
G0 X60 Z1
M150 P0 Q1
M156 P4 K1
G1 Z-5 F100
M155 K1
M151 P15
M5
M2
"""


def _schedule(tmp_path, rpm, law="rst+zpetc"):
    prog = tmp_path / "cam.ngc"
    prog.write_text(_PROGRAM.format(rpm=rpm))
    r = check_program(prog.read_text(), filename=str(prog))
    assert r.ok, r.diagnostics.format()
    return schedule_job(r.job, LATHE, loop=_loop(law, 3 * rpm / 60.0))


def test_a_table_too_fast_for_the_current_is_an_error_on_its_line_and_the_way_out_passes(tmp_path):
    (tmp_path / "profiles").mkdir()
    (tmp_path / "profiles" / "4.toml").write_text(
        "[[harmonic]]\nlobes = 3\namplitude_pp_um = 10.0\n"
        "[[harmonic]]\nlobes = 2\namplitude_pp_um = 6.0\nphase_deg = 45.0\n")
    s = _schedule(tmp_path, 3000)
    errs = [d for d in s.diagnostics.items if d.severity == "error"]
    assert [d.code for d in errs] == ["E_CURRENT"] and errs[0].span.line == 5
    msg = errs[0].message
    assert msg.startswith("M156: at 3000 rpm M156 P4 needs 0.13") and " deg (harmonics up to 3 at 150 Hz)" in msg
    assert "the amplifier gives 0.15 A, 0.128 A of it" in msg
    sop = next(o for o in s.ops if o.kind == "profile_table")
    rpm_out = next(w for w in sop.way_outs if w.kind == "rpm")
    assert f"reduce the speed to <= {rpm_out.value:.0f} rpm" in msg and 2500 < rpm_out.value < 3000
    assert _schedule(tmp_path, int(rpm_out.value)).ok
    assert not _schedule(tmp_path, int(rpm_out.value) + 10).ok


def test_a_table_the_loop_cannot_follow_is_e_tracking_with_another_law(tmp_path):
    (tmp_path / "profiles").mkdir()
    (tmp_path / "profiles" / "4.toml").write_text(
        "[[harmonic]]\nlobes = 3\namplitude_pp_um = 10.0\n"
        "[[harmonic]]\nlobes = 2\namplitude_pp_um = 6.0\nphase_deg = 45.0\n")
    s = _schedule(tmp_path, 2000, law="rst")
    assert s.diagnostics.codes() == ["E_TRACKING"]
    assert "use the rst+zpetc law (--law rst+zpetc)" in s.diagnostics.items[0].message
    assert _schedule(tmp_path, 2000, law="rst+zpetc").ok
