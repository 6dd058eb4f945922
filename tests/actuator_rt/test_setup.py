"""Tests of actuator_rt.setup: every law's feedforward, its predicted tracking, the repetitive lead.

The laws are checked against oracles that do not share their code: the reference model's
transfer function written out, the closed loop simulated tick by tick through the filter's own
difference equation (``linear_sim.zpetc_setpoints``), and the dry run of the elliptical disk.
"""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from actuator_rt.actuator_config import ActuatorConfig, ControllerConfig
from actuator_rt.design.linear_sim import zpetc_setpoints
from actuator_rt.design_cache import cached_designs
from actuator_rt.setup import LAWS, loop_setup, setup_for
from spindle_sync.config import load_config
from tests.spindle_sync.part_figures import error_harmonic_pp, within_tolerance

LATHE = load_config("actuators", "lathe", ActuatorConfig)
TARGETS = load_config("controllers", "lathe", ControllerConfig)
CPR = 16384
DT = LATHE.plant.dt_s
ELLIPSE_HZ = 2 * 1280 / 60               # the thesis' elliptical cut, Sec 5.2
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _setup(law, freq_hz=ELLIPSE_HZ, targets=TARGETS):
    return setup_for(LATHE, targets, law, encoder_counts_per_rev=CPR).for_profile(freq_hz)


def _steady_sine(setup, freq_hz, n_periods=40):
    """Amplitude and phase of y and u for a unit sine set-point, simulated tick by tick through
    the feedforward's difference equation and the closed loop (the oracle of ``tracking``)."""
    n = int(round(n_periods / (freq_hz * DT)))
    t = np.arange(n) * DT
    yd = np.sin(2 * np.pi * freq_hz * t)
    r = zpetc_setpoints(setup.zpetc, yd) if setup.zpetc is not None else yd
    y, u = setup.closed_loop.simulate(r, np.zeros(n))
    tail = slice(n // 2, n - 40)           # settled, and clear of the preview's held end
    w = 2 * np.pi * freq_hz * t[tail]
    basis = np.column_stack([np.cos(w), np.sin(w), np.ones_like(w)])

    def phasor(x):                         # least squares: x = a cos + b sin + c
        a, b, _ = np.linalg.lstsq(basis, x[tail], rcond=None)[0]
        return complex(b, a)               # relative to sin(w t): b sin + a cos = Im(... )
    ref = phasor(yd)
    return phasor(y) / ref, phasor(u) / ref


def test_every_law_has_a_feedforward_and_the_laws_stay_distinct():
    kinds = {law: _setup(law).feedforward for law in LAWS}
    assert kinds == {"rst+zpetc": "zpetc", "rst": "lag preview", "state-feedback": "zpetc",
                     "pid": "zpetc"}
    # the same feedback law, two feedforwards: rst keeps the RST loop's gain, rst+zpetc inverts it
    assert abs(_setup("rst").response(300.0)) < 0.7 < 0.97 < abs(_setup("rst+zpetc").response(300.0))
    # without a profile, rst is the RST loop alone
    plain = setup_for(LATHE, TARGETS, "rst", encoder_counts_per_rev=CPR).for_profile(None)
    assert plain.zpetc is None and plain.zpetc_block is None and plain.preview_ticks == 0


def test_a_hold_runs_the_feedback_law_as_designed():
    """No profile: the state feedback and the PID run alone (a ZPETC's sharp corners would only
    sharpen the cutting force's steps at the end of an in-feed); rst+zpetc keeps its ZPETC."""
    for law in LAWS:
        s = setup_for(LATHE, TARGETS, law, encoder_counts_per_rev=CPR).for_profile(None)
        assert s.feedforward == ("zpetc" if law == "rst+zpetc" else "none"), law
        assert s.repetitive is None and s.profile_hz is None
        assert (s.zpetc_block is None) == (law != "rst+zpetc")


def test_a_ramp_asks_the_amplifier_for_the_command_step_response_peak():
    """The peak command per um of a step is the largest dU/dt per um/s of a ramp: the feedback
    law alone asks ~1 / DC gain, behind a ZPETC 2.4 times that (its burst at a corner).  The
    oracle is the C controller stage closed around the C plant (amplifier, noise and
    quantisation off): the code that runs, not the linear model the property is computed on."""
    from actuator_rt import rt
    from actuator_rt.nonlinear_plant import NonlinearPlant
    dc = sum(LATHE.plant.num) / sum(LATHE.plant.den)
    plant = NonlinearPlant(LATHE, amplifier=False, noise=False, quantization=False, force=False)
    for law in LAWS:
        s = setup_for(LATHE, TARGETS, law, encoder_counts_per_rev=CPR).for_profile(ELLIPSE_HZ)
        core = rt.RealTimeCore.for_actuator(LATHE)
        core.load_feedback(s.kind, s.feedback_block)
        if s.zpetc_block is not None:
            core.load_zpetc(s.zpetc_block)
        core.load_plant(plant)
        n, rate = 800, 1000.0                               # um/s
        k = np.arange(n)
        u = core.run_sil(np.where(k < 100, 0.0, (k - 100) * rate * DT)).u_v
        peak_rate = np.max(np.abs(np.diff(u))) / DT         # V/s
        assert peak_rate == pytest.approx(rate * s.command_step_peak_v_per_um, rel=0.01), law
        ratio = s.command_step_peak_v_per_um * dc
        assert (1.0 <= ratio < 1.05) if law == "rst" else (2.3 < ratio < 2.5), (law, ratio)


def test_the_servo_closes_the_reference_model_so_the_rst_zpetc_inverts_it():
    """State feedback r -> y is z^-d t0 (b1 z + b0) / Am, the RST loop's: one ZPETC serves both."""
    d = cached_designs(LATHE, TARGETS)
    num, delay = d.reference_model.with_plant_zero(d.plant)
    f = np.linspace(1.0, 2000.0, 300)
    z = np.exp(2j * np.pi * f * DT)
    model = z ** -delay * (num[0] * z + num[1]) / np.polyval(d.reference_model.den, z)
    for law in ("state-feedback", "rst"):
        got = setup_for(LATHE, TARGETS, law, encoder_counts_per_rev=CPR).feedback_response(f)
        assert np.max(np.abs(got - model)) < 1e-9, law
    assert _setup("state-feedback").zpetc == d.zpetc


@pytest.mark.parametrize("law", ["rst+zpetc", "state-feedback", "pid"])
def test_zpetc_laws_are_zero_phase_at_every_frequency_with_the_plant_zeros_gain(law):
    """Tool / program = |B-(e^jwh)|^2 / B-(1)^2, B- the plant's numerator (Eq 4.57): exact."""
    s = _setup(law)
    f = np.linspace(1.0, 1000.0, 200)
    tool, _ = s.tracking(f)
    b1, b0 = LATHE.plant.num
    q = np.exp(-2j * np.pi * f * DT)
    expected = np.abs(b1 + b0 * q) ** 2 / (b1 + b0) ** 2
    assert np.max(np.abs(np.angle(tool))) < 1e-7
    assert np.max(np.abs(np.abs(tool) - expected)) < 1e-7
    assert abs(tool[0] - 1.0) < 1e-5 and abs(s.response(ELLIPSE_HZ)) == pytest.approx(0.99941, abs=1e-5)


def test_the_pid_zpetc_cancels_exactly_the_pid_zeros():
    d = cached_designs(LATHE, TARGETS)
    t = d.pid.rst()[2]
    assert np.allclose(d.pid_zpetc.den, t / t[0], rtol=0, atol=1e-12)
    num, den = d.pid.closed_loop_q(d.plant)
    # ascending powers of q read as descending powers of z: the loop's poles, all stable
    assert np.all(np.abs(np.roots(den)) < 1.0)
    assert sum(num) / sum(den) == pytest.approx(1.0, abs=1e-12)          # the integrator
    assert sum(d.pid_zpetc.num) / sum(d.pid_zpetc.den) == pytest.approx(1.0, abs=1e-12)
    # against the PID simulated tick by tick: the ZPETC in front makes y follow the set-point
    from actuator_rt.design.linear_sim import simulate_pid
    n = 3000
    yd = np.sin(2 * np.pi * 100.0 * np.arange(n) * DT)
    y = simulate_pid(d.plant, d.pid, zpetc_setpoints(d.pid_zpetc, yd)).y
    assert np.max(np.abs(y[1000:2900] - yd[1000:2900])) < 0.01


@pytest.mark.parametrize("freq_hz", [10.0, ELLIPSE_HZ, 100.0, 500.0])
def test_the_lag_preview_makes_up_the_rst_lag_exactly_at_the_profile_frequency(freq_hz):
    s = _setup("rst", freq_hz)
    assert s.feedforward == "lag preview" and s.zpetc.den == (1.0,)
    taps = np.array(s.zpetc.num)
    assert np.all(taps >= 0.0) and taps.sum() == pytest.approx(1.0, abs=1e-15)   # convex
    assert s.lag_deg(freq_hz) == pytest.approx(0.0, abs=1e-9)
    # the gain is the feedback loop's (times the interpolation's, <= 1)
    assert abs(s.response(freq_hz)) <= abs(s.feedback_response(freq_hz)) + 1e-12
    lag = s.feedback_lag_rad(freq_hz)
    assert s.preview_ticks == math.ceil(lag / (2 * math.pi * freq_hz * DT) - 1e-12)


def test_the_lag_is_unwrapped_from_dc():
    """At 500 Hz the RST loop lags 295 deg, not -65: what the lag preview makes up there.

    The old repetitive read lead took the principal value (+65 deg, clamped to 0 ticks): the
    table then learnt with the wrong timing and the 10-lobe 500 Hz profile tracked 12 um RMS
    (issue 11)."""
    s = setup_for(LATHE, TARGETS, "rst+zpetc", encoder_counts_per_rev=CPR)
    assert math.degrees(s.feedback_lag_rad(500.0)) == pytest.approx(295.2, abs=0.5)
    # continuous in frequency, no jump where the principal value wraps
    f = np.linspace(1.0, 2400.0, 400)
    lags = s.feedback_lag_rad(f)
    assert np.all(np.diff(lags) > 0.0)
    # the 10 Hz grid behind it unwraps as a 0.5 Hz one does, for every law and both actuators
    for name in ("lathe", "bench"):
        act = load_config("actuators", name, ActuatorConfig)
        ctl = load_config("controllers", name, ControllerConfig)
        for law in ("rst", "state-feedback", "pid"):
            loop = setup_for(act, ctl, law, encoder_counts_per_rev=CPR)
            fine = np.linspace(0.0, 2500.0, 5001)
            lag = -np.unwrap(np.angle(loop.closed_loop.freq_response(fine, 0, 0)))
            assert np.max(np.abs(loop.feedback_lag_rad(fine[1:]) - lag[1:])) < 1e-9, (name, law)


def test_the_repetitive_table_reads_ahead_by_the_loop_delay_over_its_pass_band():
    """Every harmonic the loop passes is learnt, so the read lead is the loop's mean delay
    there (|T|^2-weighted up to |T| = 1/2), not its lag at the profile's frequency alone."""
    dt = DT
    for law, expected in (("rst+zpetc", 9.03), ("rst", 9.03), ("state-feedback", 9.03), ("pid", 9.0)):
        s = setup_for(LATHE, TARGETS, law, encoder_counts_per_rev=CPR)
        assert s.feedback_delay_ticks == pytest.approx(expected, abs=0.01), law
        for f in (10.0, ELLIPSE_HZ, 500.0):
            assert s.for_profile(f).repetitive.lead_ticks == pytest.approx(s.feedback_delay_ticks)
    # the PID's delay is anything but constant: 11.0 ticks at 10 Hz, 7.7 at 300 Hz
    pid = setup_for(LATHE, TARGETS, "pid", encoder_counts_per_rev=CPR)
    ticks = pid.feedback_lag_rad(np.array([10.0, 300.0])) / (2 * np.pi * np.array([10.0, 300.0]) * dt)
    assert ticks[0] == pytest.approx(10.97, abs=0.02) and ticks[1] == pytest.approx(7.72, abs=0.02)


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("freq_hz", [ELLIPSE_HZ, 300.0])
def test_tracking_predicts_what_the_loop_does_tick_by_tick(law, freq_hz):
    s = _setup(law, freq_hz)
    tool, volts = s.tracking(freq_hz)
    y_sim, u_sim = _steady_sine(s, freq_hz)
    assert abs(tool[0] - y_sim) < 2e-3 * abs(y_sim)
    assert abs(volts[0] - u_sim) < 2e-3 * abs(u_sim)


def test_tracking_with_design_hz_is_the_set_up_a_profile_there_would_get():
    s = _setup("rst", ELLIPSE_HZ)
    f = np.array([20.0, 100.0, 400.0])
    tool, volts = s.tracking(f, design_hz=f)
    for k, fk in enumerate(f):
        t2, v2 = _setup("rst", fk).tracking(fk)
        assert tool[k] == pytest.approx(t2[0], abs=1e-12) and volts[k] == pytest.approx(v2[0], abs=1e-12)
    # the ZPETC does not depend on the profile
    z = _setup("pid")
    assert np.array_equal(z.tracking(f, design_hz=f)[0], z.tracking(f)[0])


@pytest.mark.parametrize("law", LAWS)
def test_a_retract_through_any_law_never_moves_toward_the_work(law):
    """A 15 um retract at the drive's rate, through the feedforward and the linear loop: the
    tool never goes above where it started (a feedforward that overshoots would)."""
    s = _setup(law)
    n = 1200
    k = np.arange(n)
    yd = np.where(k < 300, 0.0, np.maximum(-(k - 300) * 5411.0 * DT, -15.0))
    r = zpetc_setpoints(s.zpetc, yd) if s.zpetc is not None else yd
    y, _ = s.closed_loop.simulate(r, np.zeros(n))
    assert y.max() <= 1e-6
    assert y[-1] == pytest.approx(-15.0, abs=0.01)


def test_without_the_zpetc_the_laws_fall_back_to_the_lag_preview():
    off = dataclasses.replace(TARGETS, zpetc=dataclasses.replace(TARGETS.zpetc, enabled=False))
    for law in ("state-feedback", "pid"):
        s = _setup(law, targets=off)
        assert s.feedforward == "lag preview" and s.lag_deg(ELLIPSE_HZ) == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(ValueError, match=r"disables the ZPETC.*use --law rst"):
        loop_setup(cached_designs(LATHE, off), LATHE, off, "rst+zpetc", encoder_counts_per_rev=CPR)


# -- the acceptance: the elliptical disk with each law, force on (12L14) ---------------------------
@pytest.fixture(scope="module")
def disk_runs():
    from spindle_sync.dryrun import DryRunOptions, run_dry
    from spindle_sync.material_config import MaterialConfig
    from spindle_sync.metrics import compute_metrics
    from spindle_sync.prepare import prepare
    text = (EXAMPLES / "elliptical-disk.ngc").read_text()
    material = load_config("materials", "12l14", MaterialConfig)
    runs = {}
    for law in LAWS:
        prep = prepare(text, filename="elliptical-disk.ngc", law=law)
        assert prep.ok, [d.format() for d in prep.diagnostics.items]
        result = run_dry(prep, DryRunOptions(material=material))
        runs[law] = (prep, result, compute_metrics(result)[0])
    return runs


@pytest.mark.parametrize("law", LAWS)
def test_every_law_cuts_the_elliptical_disk_within_tolerance(disk_runs, law):
    prep, result, doc = disk_runs[law]
    ok, fig = within_tolerance(doc, result)
    prof = next(o for o in doc["ops"] if o["kind"] == "profile")
    print(f"{law}: form {fig['form_um']:.3f} um p-p over {fig['stations']} stations "
          f"({fig['form_with_edges_um']:.3f} with the exit face), part phase {fig['phase_deg']:.3f} "
          f"deg, op phase {prof['phase_error_deg']:.3f} deg, tracking {prof['tracking_rms_um']:.3f} "
          f"um RMS, predicted {prof['predicted_error_pp_um']:.3f} um")
    assert prof["freq_hz"] == pytest.approx(42.67, abs=0.005)
    assert fig["stations"] >= 16
    assert ok, fig
    assert prof["tracking_rms_um"] < 0.05
    # what feasibility predicted: the loop's residual before any learning
    assert prof["predicted_error_pp_um"] < 0.25


@pytest.mark.parametrize("law", LAWS)
def test_every_law_holds_the_runout_removal_over_its_400_revolutions(law):
    """examples/eccentricity-removal.ngc (1 lobe, 10 Hz, 400 revolutions along 20 mm): the
    repetitive table learns for minutes; read with the PID's lag at 10 Hz (11 ticks) instead of
    its delay over the pass band it diverged and tripped amplifier_current."""
    from dataclasses import replace as _replace

    from spindle_sync.dryrun import DryRunOptions, run_dry
    from spindle_sync.material_config import MaterialConfig
    from spindle_sync.metrics import compute_metrics
    from spindle_sync.prepare import prepare
    from spindle_sync.workpiece import infer_workpiece
    prep = prepare((EXAMPLES / "eccentricity-removal.ngc").read_text(),
                   filename="eccentricity-removal.ngc", law=law)
    assert prep.ok
    blank = _replace(infer_workpiece(prep.expansion.check.moves), eccentricity_um=7.7,
                     eccentricity_phase_deg=37.0)
    res = run_dry(prep, DryRunOptions(material=load_config("materials", "12l14", MaterialConfig),
                                      workpiece=blank))
    doc = compute_metrics(res)[0]
    ok, fig = within_tolerance(doc, res)
    prof = next(o for o in doc["ops"] if o["kind"] == "profile")
    print(f"{law}: {fig}, tracking {prof['tracking_rms_um']:.3f} um RMS")
    assert ok, fig
    assert prof["tracking_rms_um"] < 0.05


PLUNGE_ELLIPSE = """(plunge-and-dwell ellipse, thesis Sec 5.2 cut as a plunge: the ellipse runs before the)
(tool touches, the slide plunges to the finished 100 mm diameter, dwells 2 s, backs off)
G21 G18 G7 G90 G40 G80
T1 M6
G97 S1280 M3
G0 X104 Z1
G0 Z-1.5
M150 P-15
G0 X100.2
M150 P0 Q2
M154 P30 Q2 R0 K1
M159 Q5                   (the ellipse at full size, in the air)
G95 G1 X100 F0.02
G4 P2                     (the slide stands, the piezo cuts the ellipse)
G1 X100.2
M155 K1
M150 P-15
M159 Q10
G0 X110
G0 Z10
M5
M2
"""


@pytest.mark.parametrize("law", LAWS)
def test_every_law_tracks_the_ellipse_of_a_plunge_and_dwell_in_phase(law):
    """The profile under way when the tool meets the part (the full 10 um chip a revolution),
    the slide standing while it is cut: the dwell's last revolution in phase within 0.1 deg, the
    2-lobe tracking error learnt away.  The part's own figures (form, phase on its stations) are
    printed, not judged: they depend on the surface model (issue 11 item 3), 0.01-0.02 deg here
    and 0.10-0.12 deg with i11b's sub-tick cut."""
    from dataclasses import replace as _replace

    from spindle_sync.dryrun import DryRunOptions, run_dry
    from spindle_sync.material_config import MaterialConfig
    from spindle_sync.metrics import compute_metrics, phase_error_by_rev
    from spindle_sync.prepare import prepare
    from spindle_sync.workpiece import infer_workpiece
    prep = prepare(PLUNGE_ELLIPSE, filename="plunge-ellipse.ngc", law=law)
    assert prep.ok, [d.format() for d in prep.diagnostics.items]
    stock = _replace(infer_workpiece(prep.expansion.check.moves), blank_diameter_mm=100.1)
    res = run_dry(prep, DryRunOptions(material=load_config("materials", "12l14", MaterialConfig),
                                      workpiece=stock))
    doc = compute_metrics(res)[0]
    prof = next(o for o in doc["ops"] if o["kind"] == "profile")
    assert prof["freq_hz"] == pytest.approx(42.67, abs=0.005)
    stations = [s for s in doc["surface"]["stations"] if s["profile_line"] == prof["line"]]
    wp = res.surface
    z = [st["z_mm"] for st in stations]
    # the profile's stations cover the tool's width (however wide a station is)
    assert stations and max(z) - min(z) + wp.station_width_mm >= wp.tool_width_mm - 1e-9
    _, pe = phase_error_by_rev(res.true_phase_rev, res.position_um, res.ideal_um, 2,
                               res.ideal_gain >= 1.0 - 1e-12)
    form = max(s["profile_error_pp_um"] for s in stations)
    phase = max(abs(s["phase_error_deg"]) for s in stations)
    harmonic = error_harmonic_pp(res, 2)
    print(f"{law}: form {form:.3f} um p-p, part phase {phase:.4f} deg, last revolution "
          f"{pe[-1]:.4f} deg, 2-lobe error {harmonic:.4f} um p-p, "
          f"{doc['amplifier']['saturated_ticks']} limited ticks")
    assert abs(pe[-1]) < 0.1
    assert harmonic < 0.01
