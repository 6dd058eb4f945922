"""Tests of spindle_sync.feasibility: Table 5.1 and the verdicts on the lathe actuator."""

import dataclasses
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from actuator_rt.actuator_config import ActuatorConfig, ControllerConfig
from actuator_rt.envelope import AmplifierEnvelope
from spindle_sync.config import load_config
from spindle_sync.feasibility import (PROFILE_CURRENT_MARGIN, TRACKING_SHARE, actuation_freq_hz,
                                      check_position, check_profile, check_ramp)
from spindle_sync.spindle import SpeedCommand
from spindle_sync.way_out import join
from tests.spindle_sync.part_figures import error_harmonic_pp

# Thesis Table 5.1: ellipse (2 lobes) at 360 m/min: diameter mm -> rpm, Hz
TABLE_5_1 = [(114.3, 1003, 33.4), (101.6, 1128, 37.6), (88.9, 1289, 43.0), (76.2, 1504, 50.1),
             (63.5, 1805, 60.1), (50.8, 2256, 75.2), (38.1, 3008, 100.3), (25.4, 4511, 150.4),
             (12.7, 9023, 300.8), (6.35, 18046, 601.5)]
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.fixture(scope="module")
def lathe():
    return load_config("actuators", "lathe", ActuatorConfig)


@pytest.fixture(scope="module")
def lathe_bouc_wen(lathe):
    """The lathe actuator with its Bouc-Wen stage switched on (the bundled file keeps it off)."""
    return replace(lathe, hysteresis=replace(lathe.hysteresis, enabled=True))


@pytest.fixture(scope="module")
def loops(lathe):
    """The loop of each law, set up for a profile at ``f`` (as prepare() does)."""
    from actuator_rt.setup import LAWS, setup_for
    targets = load_config("controllers", "lathe", ControllerConfig)
    base = {law: setup_for(lathe, targets, law, encoder_counts_per_rev=16384) for law in LAWS}
    return lambda law, f: base[law].for_profile(f)


@pytest.mark.parametrize("diameter_mm, rpm, freq_hz", TABLE_5_1)
def test_table_5_1_speed_and_frequency(diameter_mm, rpm, freq_hz):
    n = SpeedCommand().g96(360.0).rpm(diameter_mm)
    assert round(n) == rpm
    assert abs(actuation_freq_hz(n, 2) - freq_hz) <= 0.1 + 1e-9


def _table_5_1(lathe, loop):
    verdicts = {}
    for d, _, _ in TABLE_5_1:
        rpm = SpeedCommand().g96(360.0).rpm(d)
        r = check_profile(lathe, rpm, 30.0, lobes=2, loop=loop and loop(2 * rpm / 60),
                          surface_m_per_min=360.0)
        verdicts[d] = {c.name for c in r.failed}
    return verdicts


def test_table_5_1_verdicts_on_the_lathe_actuator(lathe, loops):
    """30 um p-p ellipse about offset 0 with the rst+zpetc loop: the current of its command binds
    from 50.8 mm down, the ZPETC's residual gain at 300 Hz, the slew rate at 601 Hz."""
    v = _table_5_1(lathe, lambda f: loops("rst+zpetc", f))
    assert all(not v[d] for d in (114.3, 101.6, 88.9, 76.2, 63.5))
    assert v[50.8] == v[38.1] == v[25.4] == {"current"}
    assert v[12.7] == {"current", "tracking"}
    assert v[6.35] == {"current", "tracking", "slew"}
    # without a loop: the quasi-static command, no tracking prediction
    q = _table_5_1(lathe, None)
    assert all(not q[d] for d in (114.3, 101.6, 88.9, 76.2, 63.5))
    assert q[12.7] == {"current"} and q[6.35] == {"current", "slew"}


def test_quasi_static_current_follows_pi_f_c_vpp(lathe):
    """Without a loop: I = pi f C V_pp, V_pp = pp / DC gain, C at the centre of the swing."""
    r = check_profile(lathe, 4511.0, 30.0, lobes=2, offset_um=-5.0)
    current = r.check("current")
    dc = sum(lathe.plant.num) / sum(lathe.plant.den)
    u_abs = lathe.amplifier.bias_v + (-5.0) / dc
    c_f = lathe.piezo.capacitance_nf * 1e-9 * (1 + lathe.piezo.capacitance_rise_per_v * u_abs)
    expected = math.pi * (2 * 4511.0 / 60) * c_f * (30.0 / dc)
    assert current.value == pytest.approx(expected, rel=1e-9)
    assert current.limit == pytest.approx(PROFILE_CURRENT_MARGIN * lathe.amplifier.current_limit_a)
    assert not current.ok


@pytest.mark.parametrize("law", ["rst+zpetc", "rst", "pid"])
def test_current_is_that_of_what_the_loop_commands(lathe, loops, law):
    """With a loop, V_pp is the loop's own command: |u / set-point| of its closed loop and
    feedforward, computed here from the closed loop and the filter directly."""
    f = 500.0
    loop = loops(law, f)
    r = check_profile(lathe, 3000.0, 4.0, lobes=10, loop=loop)
    u = loop.closed_loop.freq_response(np.array([f]), 0, 1)[0]
    if loop.zpetc is not None:
        u *= loop.zpetc.prefilter_response(np.array([f]))[0]
    env = AmplifierEnvelope.from_config(lathe)
    assert r.check("current").value == pytest.approx(math.pi * f * env.capacitance_f(0.0) * abs(u) * 4.0,
                                                     rel=1e-9)
    # near the plant's 461 Hz resonance the loop needs less than the quasi-static pp / DC gain
    assert abs(u) < 0.5 / env.um_per_v()


@pytest.mark.parametrize("law", ["rst+zpetc", "rst", "state-feedback", "pid"])
def test_tracking_prediction_is_one_minus_the_response_times_the_amplitude(lathe, loops, law):
    for rpm, pp, lobes in ((1280.0, 30.0, 2), (1805.0, 30.0, 2), (3000.0, 3.0, 10)):
        f = lobes * rpm / 60
        loop = loops(law, f)
        r = check_profile(lathe, rpm, pp, lobes=lobes, loop=loop, form_tolerance_um=0.5)
        t = r.check("tracking")
        assert t.value == pytest.approx(abs(1 - loop.response(f)) * pp, rel=1e-9)
        assert t.limit == pytest.approx(TRACKING_SHARE * 0.5) and t.ok == (t.value <= t.limit)
        assert t.max_pp_um == pytest.approx(t.limit / abs(1 - loop.response(f)), rel=1e-9)
    # the elliptical disk passes with every law; rst leaves 0.18 um of its 30 um (its gain)
    r = check_profile(lathe, 1280.0, 30.0, loop=loops(law, 2 * 1280 / 60))
    assert r.ok
    assert r.check("tracking").value == pytest.approx(0.177 if law == "rst" else 0.018, abs=0.002)


@pytest.mark.parametrize("law, rpm", [("rst+zpetc", 1280), ("rst", 1280), ("rst", 1504),
                                      ("state-feedback", 1280), ("pid", 1280)])
def test_the_predicted_form_error_is_what_the_dry_run_cuts_before_any_learning(law, rpm):
    """The elliptical disk through the whole dry run (the C loop, the non-linear plant with its
    amplifier, sensor noise and encoder), repetitive table and force off: the tracking error at
    the profile's harmonic is the ``predicted_error_pp_um`` feasibility judged the op on."""
    from spindle_sync.dryrun import DryRunOptions, run_dry
    from spindle_sync.prepare import prepare
    text = (EXAMPLES / "elliptical-disk.ngc").read_text().replace("G97 S1280", f"G97 S{rpm}")
    prep = prepare(text, filename="elliptical-disk.ngc", law=law)
    assert prep.ok, [d.format() for d in prep.diagnostics.items]
    predicted = next(o for o in prep.schedule.ops if o.kind == "profile").predicted_error_pp_um
    simulated = error_harmonic_pp(run_dry(prep, DryRunOptions(material=None, repetitive=False)), 2)
    print(f"{law} {rpm} rpm: predicted {predicted:.4f} um p-p, simulated {simulated:.4f} um p-p")
    assert simulated == pytest.approx(predicted, rel=0.1, abs=0.004)


def _apply(lathe, loops, law, r, way, rpm, pp, lobes, offset=0.0):
    """The profile with one way out applied, checked with the loop a program so changed gets."""
    if way.kind == "rpm":
        rpm = way.value
    elif way.kind == "pp_um":
        pp = way.value
    elif way.kind == "offset_um":
        offset = way.value
    elif way.kind == "law":
        law = way.text.split("--law ")[1].rstrip(")")
    return check_profile(lathe, rpm, pp, lobes=lobes, offset_um=offset,
                         loop=loops(law, lobes * rpm / 60))


CASES = [(3000.0, 10.0, 10, 0.0), (9023.0, 30.0, 2, 0.0), (2256.0, 30.0, 2, 0.0),
         (1805.0, 30.0, 2, 0.0), (18046.0, 30.0, 2, 0.0), (1280.0, 30.0, 2, -10.0),
         (600.0, 15.4, 1, 5.0), (4000.0, 2.0, 20, 0.0)]


@pytest.mark.parametrize("law", ["rst+zpetc", "rst", "state-feedback", "pid"])
@pytest.mark.parametrize("rpm, pp, lobes, offset", CASES)
def test_every_way_out_passes_every_check_when_applied(lathe, loops, law, rpm, pp, lobes, offset):
    loop = loops(law, lobes * rpm / 60)
    r = check_profile(lathe, rpm, pp, lobes=lobes, offset_um=offset, loop=loop,
                      surface_m_per_min=360.0)
    if r.ok:
        assert not r.way_outs
        return
    assert r.way_outs, [c.message for c in r.failed]
    assert all(c.way_out == join(r.way_outs) for c in r.failed)     # one advice, every check
    for w in r.way_outs:
        assert _apply(lathe, loops, law, r, w, rpm, pp, lobes, offset).ok, w
        if w.kind == "rpm":
            # "<= N rpm" holds for every lower speed too, and at the G96 diameter named
            for n in np.linspace(w.value / 50, w.value, 25):
                assert _apply(lathe, loops, law, r, dataclasses.replace(w, value=n), rpm, pp,
                              lobes, offset).ok, n
            assert SpeedCommand().g96(360.0).rpm(w.diameter_mm) <= w.value
            assert f"<= {w.value:.0f} rpm" in w.text and f">= {w.diameter_mm:.1f} mm" in w.text
        if w.kind == "pp_um":
            assert f"<= {w.value:.1f} um p-p" in w.text
            # the amplitude is the largest to 0.1 um: 0.1 um more fails
            assert not _apply(lathe, loops, law, r, dataclasses.replace(w, value=w.value + 0.1),
                              rpm, pp, lobes, offset).ok


def test_the_500_hz_case_of_issue_11(lathe, loops):
    """10 lobes at 3000 rpm: the old way out (4.3 um p-p) is not offered; what is, passes."""
    r = check_profile(lathe, 3000.0, 10.0, lobes=10, loop=loops("rst+zpetc", 500.0))
    assert {c.name for c in r.failed} == {"current", "tracking"}
    assert r.check("current").value == pytest.approx(0.151, abs=0.002)
    assert [(w.kind, w.value) for w in r.way_outs] == [("rpm", 1598.0), ("pp_um", 3.1)]
    old = check_profile(lathe, 3000.0, 4.3, lobes=10, loop=loops("rst+zpetc", 500.0))
    assert [c.name for c in old.failed] == ["tracking"]      # 7.9 % of 4.3 um left by the ZPETC


def test_stroke_check(lathe):
    # the thesis ellipse: 30 um p-p about 0 fits +-16.9; about -15 um (its start) it does not
    assert check_profile(lathe, 1280.0, 30.0).checks[0].ok
    r = check_profile(lathe, 1280.0, 30.0, offset_um=-15.0)
    stroke = r.checks[0]
    assert stroke.name == "stroke" and not stroke.ok
    assert stroke.max_pp_um == pytest.approx(2 * (16.9 - 15.0))
    assert "move the offset to 0 um" in stroke.way_out and "3.8 um p-p" in stroke.way_out
    assert not any(w.kind == "rpm" for w in r.way_outs)      # the speed cannot help the stroke
    whole = check_profile(lathe, 100.0, 40.0)
    assert not whole.checks[0].ok and [w.kind for w in whole.way_outs] == ["pp_um"]
    assert whole.way_outs[0].value == pytest.approx(33.8)


def test_slew_check_uses_the_configured_limit(lathe):
    slow = dataclasses.replace(lathe, stroke=dataclasses.replace(lathe.stroke, slew_limit_um_per_s=3000.0))
    r = check_profile(slow, 1280.0, 30.0, lobes=2)
    slew = r.check("slew")
    assert slew.value == pytest.approx(math.pi * (2 * 1280.0 / 60) * 30.0)
    assert not slew.ok
    assert r.max_rpm == math.floor(3000.0 / (math.pi * 30.0 * 2 / 60))
    assert slew.max_pp_um == pytest.approx(3000.0 / (math.pi * 2 * 1280.0 / 60))


def test_no_profile_is_always_feasible_in_speed(lathe, loops):
    r = check_profile(lathe, 18046.0, 0.0, lobes=2, loop=loops("rst+zpetc", 601.5))
    assert r.ok                                  # nothing to track, nothing to drive
    r = check_profile(lathe, 18046.0, 0.0, lobes=0)
    assert r.ok and r.freq_hz == 0.0


def test_a_g96_profile_is_checked_over_the_speeds_it_meets(lathe, loops):
    """A facing profile from 1000 to 1805 rpm with rst: its lag preview is made at 1805 rpm,
    the lowest speed is checked too (the prediction is the worse of the two ends)."""
    loop = loops("rst", 2 * 1805 / 60)
    both = check_profile(lathe, 1805.0, 20.0, loop=loop, min_rpm=1000.0)
    top = check_profile(lathe, 1805.0, 20.0, loop=loop)
    low_f = 2 * 1000 / 60
    at_low = abs(1 - loop.tracking(low_f)[0][0]) * 20.0
    assert both.check("tracking").value == pytest.approx(max(top.check("tracking").value, at_low))


def test_check_position_and_ramp(lathe):
    assert check_position(lathe, 16.9).ok
    c = check_position(lathe, 20.0, "M150 P20")
    assert not c.ok and "M150 P16.9" in c.way_out
    fast = check_ramp(lathe, -15.0, 15.0, 0.05, 18046.0)       # 30 um in 1/20 rev at 18046 rpm
    by = {c.name: c for c in fast}
    assert by["slew"].value == pytest.approx(30.0 / (0.05 * 60 / 18046.0))
    assert not by["slew"].ok and not by["current"].ok
    assert by["slew"].way_out == by["current"].way_out            # one advice for both
    # each way out of the ramp passes both checks
    revs = float(by["current"].way_out.split(">= ")[1].split(" rev")[0])
    assert all(c.ok for c in check_ramp(lathe, -15.0, 15.0, revs, 18046.0))
    assert not all(c.ok for c in check_ramp(lathe, -15.0, 15.0, revs - 0.01, 18046.0))
    rpm = float(by["current"].way_out.split("<= ")[1].split(" rpm")[0])
    assert all(c.ok for c in check_ramp(lathe, -15.0, 15.0, 0.05, rpm))


# ---- hysteresis headroom (the lathe's Bouc-Wen stage eats into the amplifier's range)
def test_hysteresis_headroom_of_the_30_um_ellipse_on_the_lathe(lathe, lathe_bouc_wen):
    from spindle_sync.feasibility import check_hysteresis
    assert check_hysteresis(lathe, 30.0) is None          # bundled: the stage is off
    lathe = lathe_bouc_wen
    c = check_hysteresis(lathe, 30.0)
    assert not c.ok and c.name == "hysteresis" and c.unit == "V"
    assert c.value == pytest.approx(520.0, abs=3.0)        # +-520 V needed, +-500 V available
    assert c.max_pp_um == pytest.approx(28.7, abs=0.1)     # the crests clip by ~0.65 um each
    assert "28.6 um p-p" in c.way_out
    assert check_hysteresis(lathe, 20.0).ok
    off = replace(lathe, hysteresis=replace(lathe.hysteresis, enabled=False))
    assert check_hysteresis(off, 30.0) is None


def test_hysteresis_headroom_matches_the_plant_simulator(lathe_bouc_wen):
    """The quasi-static stroke the check predicts is what the non-linear plant reaches at +-500 V."""
    from actuator_rt.nonlinear_plant import NonlinearPlant
    from spindle_sync.feasibility import check_hysteresis
    lathe = lathe_bouc_wen
    dt = lathe.plant.dt_s
    t = np.arange(int(1.5 / dt)) * dt
    u = 500.0 * np.sin(2 * np.pi * 2.0 * t)                 # 2 Hz: far below every dynamic
    run = NonlinearPlant(lathe, noise=False, quantization=False).run(u)
    y = run.position_um[t > 0.5]
    c = check_hysteresis(lathe, 30.0)
    assert y.max() == pytest.approx(c.max_pp_um / 2.0, abs=0.05)
    assert -y.min() == pytest.approx(c.max_pp_um / 2.0, abs=0.05)
