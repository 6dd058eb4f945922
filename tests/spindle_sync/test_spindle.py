"""Tests of spindle_sync.spindle: commanded speed (G96/G97, clamp, M152/M153) and the drive model."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from spindle_sync.config import ConfigError, load_mapping
from spindle_sync.spindle import SpeedCommand, SpindleModel, SpindleSettings, rate_limit, surface_speed_rpm


def test_surface_speed_formula():
    # N = V / (pi D): 360 m/min at 114.3 mm (Table 5.1: 1003 rpm)
    assert surface_speed_rpm(360.0, 114.3) == pytest.approx(360_000 / (math.pi * 114.3))
    np.testing.assert_allclose(surface_speed_rpm(240.0, [120.0, 60.0]),
                               [240_000 / (math.pi * 120), 240_000 / (math.pi * 60)])


def test_g96_clamp_and_machine_limit():
    cmd = SpeedCommand(max_rpm=4000.0).g96(360.0, clamp_rpm=2500.0)     # G96 S360 D2500
    np.testing.assert_allclose(cmd.rpm([114.3, 25.4, 0.0]), [360_000 / (math.pi * 114.3), 2500.0, 2500.0])
    assert cmd.with_clamp(None).rpm(0.0) == 4000.0                      # the machine limit remains
    assert cmd.g97(5000.0).rpm(10.0) == 4000.0                          # machine limit in G97 too
    assert cmd.g97(3000.0).rpm(10.0) == 3000.0                          # the G96 clamp is not
    assert cmd.g97(1000.0).g96(200.0).clamp_rpm == 2500.0               # the clamp is modal
    assert SpeedCommand().g96(0.0).rpm(0.0) == 0.0


def test_m152_m153_in_g96():
    """M152 P50 at 114.3 mm in G96 360 m/min: G97 at half the rpm there; M153 restores G96."""
    g96 = SpeedCommand().g96(360.0, clamp_rpm=3000.0)
    slow = g96.m152(50.0, diameter_mm=114.3)
    assert slow.mode == "G97" and slow.reduction_pct == 50.0
    assert slow.rpm(10.0) == pytest.approx(0.5 * 360_000 / (math.pi * 114.3))   # no longer with D
    back = slow.m153()
    assert back.mode == "G96" and back.value == 360.0 and back.reduction_pct is None
    assert back.rpm(25.4) == 3000.0
    # a second M152 reduces the present speed again; M153 still restores the original command
    twice = slow.m152(50.0, diameter_mm=50.0)
    assert twice.rpm(1.0) == pytest.approx(0.25 * 360_000 / (math.pi * 114.3))
    assert twice.m153() == back
    assert SpeedCommand().g97(800.0).m153().rpm(1.0) == 800.0           # M153 with nothing to restore
    with pytest.raises(ValueError, match="1-100"):
        g96.m152(0.0, 100.0)


def test_settings_are_a_config_schema():
    s = load_mapping({"accel_rpm_per_s": 500, "speed_error_pct": -0.5}, SpindleSettings,
                     source="machine.toml", prefix="spindle.")
    assert s.accel_rpm_per_s == 500.0 and s.speed_error_pct == -0.5
    with pytest.raises(ConfigError, match="wrong unit"):
        load_mapping({"accel_rpm_per_min": 500}, SpindleSettings, source="machine.toml")


def _loop_rate_limit(u, start, step):
    y, prev = [], start
    for v in u:
        prev = min(max(v, prev - step), prev + step)
        y.append(prev)
    return np.array(y)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-3000, 3000), min_size=1, max_size=40), st.floats(-3000, 3000),
       st.floats(0.1, 500.0), st.integers(1, 60))
def test_rate_limit_equals_the_tick_loop(levels, start, step, hold):
    u = np.repeat(levels, hold)
    np.testing.assert_allclose(rate_limit(u, start, step), _loop_rate_limit(u, start, step), atol=1e-6)


def test_acceleration_ramp_and_angle():
    m = SpindleModel(SpindleSettings(accel_rpm_per_s=2000.0, max_rpm=3000.0), dt_s=0.0002)
    run = m.advance(5000.0, 10_000)                 # 2 s; limited to 3000 rpm, reached after 1.5 s
    assert run.rpm.max() == pytest.approx(3000.0)
    np.testing.assert_allclose(np.diff(run.drive_rpm[:7000]), 2000.0 * 0.0002)
    # angle: 0.5 * 1.5 s * 50 rev/s + 0.5 s * 50 rev/s = 62.5 rev (+ half a tick of the ramp)
    assert run.angle_rev[-1] == pytest.approx(62.5, abs=0.01)
    assert m.time_s == pytest.approx(2.0)


def test_chunks_join_seamlessly():
    s = SpindleSettings(accel_rpm_per_s=1500.0, ripple_pct=2.0, ripple_freq_hz=7.0, speed_error_pct=0.5)
    whole = SpindleModel(s, 0.0002).advance(np.r_[np.full(3000, 900.0), np.full(4000, 300.0)], 7000)
    m = SpindleModel(s, 0.0002)
    parts = [m.advance(900.0, 1000), m.advance(900.0, 2000), m.advance(300.0, 4000)]
    np.testing.assert_allclose(np.concatenate([p.angle_rev for p in parts]), whole.angle_rev, rtol=1e-12)
    np.testing.assert_allclose(np.concatenate([p.time_s for p in parts]), whole.time_s)


def test_speed_error_ripple_and_sag():
    dt = 0.0002
    err = SpindleModel(SpindleSettings(speed_error_pct=-1.5), dt, rpm0=1280.0).advance(1280.0, 5000)
    np.testing.assert_allclose(err.rpm, 1280.0 * 0.985)
    # the thesis' problem: after 10 s at 1280 rpm a 1.5 % error is 3.2 revolutions of phase
    ten = SpindleModel(SpindleSettings(speed_error_pct=-1.5), dt, rpm0=1280.0).advance(1280.0, 50_000)
    assert 1280.0 / 6.0 - ten.angle_rev[-1] == pytest.approx(3.2, abs=1e-6)

    rip = SpindleModel(SpindleSettings(ripple_pct=1.0, ripple_freq_hz=10.0), dt, rpm0=600.0).advance(600.0, 5000)
    assert rip.rpm.max() == pytest.approx(606.0, abs=1e-3) and rip.rpm.min() == pytest.approx(594.0, abs=1e-3)
    assert rip.rpm.mean() == pytest.approx(600.0, abs=1e-6)          # 10 whole cycles in 1 s
    spectrum = np.abs(np.fft.rfft(rip.rpm - rip.rpm.mean()))
    assert np.argmax(spectrum) == 10                                  # 10 Hz in a 1 s record

    sag = SpindleModel(SpindleSettings(sag_rpm_per_n_m=2.0), dt, rpm0=500.0)
    torque = np.r_[np.zeros(100), np.full(100, 12.4)]                # 216 N at 57.5 mm
    run = sag.advance(500.0, 200, torque_n_m=torque)
    np.testing.assert_allclose(run.rpm[:100], 500.0)
    np.testing.assert_allclose(run.rpm[100:], 500.0 - 24.8)
    stall = SpindleModel(SpindleSettings(sag_rpm_per_n_m=100.0), dt, rpm0=50.0).advance(50.0, 10, 10.0)
    assert np.all(stall.rpm == 0.0)                                   # sag never turns it backwards


def test_reverse_and_g96_per_tick_command():
    dt = 0.0002
    m = SpindleModel(SpindleSettings(accel_rpm_per_s=3000.0, max_rpm=4000.0), dt, rpm0=-200.0)
    run = m.advance(-1000.0, 1000)                                    # M4 speeding up
    assert np.all(np.diff(run.angle_rev) < 0)
    # G96 facing: the command rises as the diameter falls, the drive follows within its limit
    d = np.linspace(120.0, 10.0, 50_000)
    cmd = SpeedCommand(max_rpm=4000.0).g96(360.0).rpm(d)
    m = SpindleModel(SpindleSettings(accel_rpm_per_s=3000.0, max_rpm=4000.0), dt, rpm0=float(cmd[0]))
    run = m.advance(cmd, cmd.size)
    assert np.all(np.abs(np.diff(run.drive_rpm)) <= 3000.0 * dt * (1 + 1e-9))
    assert run.drive_rpm[-1] == pytest.approx(4000.0)
    assert np.all(run.drive_rpm <= cmd + 1e-9)                        # lags, never overshoots


def test_millions_of_ticks_in_one_call():
    """2 M ticks (400 s) in one call: the rate limit holds over the whole run (its speed is
    bench/bench_components.py's)."""
    m = SpindleModel(SpindleSettings(accel_rpm_per_s=2000.0, ripple_pct=0.5, ripple_freq_hz=3.0,
                                     sag_rpm_per_n_m=0.5), 0.0002)
    cmd = np.repeat([1000.0, 300.0, 1200.0, 500.0], 500_000)           # 2 M ticks, 400 s
    run = m.advance(cmd, cmd.size, torque_n_m=5.0)
    assert run.angle_rev.size == 2_000_000
    assert np.all(np.diff(run.angle_rev) >= 0.0)             # forward from rest, never back
    assert np.all(np.abs(np.diff(run.drive_rpm)) <= 2000.0 * 0.0002 * (1 + 1e-9))


def test_bad_settings_rejected():
    with pytest.raises(ValueError):
        SpindleSettings(accel_rpm_per_s=0.0)
    with pytest.raises(TypeError):
        SpindleSettings(acceleration_rpm_per_s=1.0)                   # unknown keyword
    with pytest.raises(ValueError):
        SpindleModel(SpindleSettings(), dt_s=0.0)
    assert dataclasses.is_dataclass(SpindleSettings) and SpindleSettings.__dataclass_params__.frozen


def _numpy_model(settings, dt_s, drive_rpm, angle_rev, ticks, cmd, n, torque):
    """The spindle model's NumPy statement (the vectorised model the C replaced): the oracle
    the C must round exactly like."""
    s = settings
    cmd = np.clip(np.broadcast_to(np.asarray(cmd, dtype=float), (n,)), -s.max_rpm, s.max_rpm)
    drive = np.empty(n)
    k, prev, tol, step = 0, float(drive_rpm), s.accel_rpm_per_s * dt_s * (1.0 + 1e-12), \
        s.accel_rpm_per_s * dt_s
    while k < n:                    # follow within one step, else ramp counted from its start
        if abs(cmd[k] - prev) <= tol:
            j = k + 1
            while j < n and not abs(cmd[j] - cmd[j - 1]) > tol:
                j += 1
            drive[k:j] = cmd[k:j]
            prev, k = float(cmd[j - 1]), j
            continue
        sgn = 1.0 if cmd[k] - prev > 0.0 else -1.0
        i = k
        while i < n and not sgn * (cmd[i] - (prev + sgn * step * (i - k + 1))) <= 0.0:
            drive[i] = prev + sgn * step * (i - k + 1)
            i += 1
        prev, k = (float(drive[i - 1]) if i > k else prev), i
    t = (ticks + np.arange(1, n + 1)) * dt_s
    actual = drive * (1.0 + s.speed_error_pct / 100.0)
    if s.ripple_pct and s.ripple_freq_hz:
        actual = actual * (1.0 + s.ripple_pct / 100.0 * np.sin(2.0 * math.pi * s.ripple_freq_hz * t))
    if s.sag_rpm_per_n_m:
        sag = s.sag_rpm_per_n_m * np.abs(np.broadcast_to(np.asarray(torque, dtype=float), (n,)))
        actual = np.sign(actual) * np.maximum(np.abs(actual) - sag, 0.0)
    return t, actual, angle_rev + np.cumsum(actual) * (dt_s / 60.0), drive


@pytest.mark.parametrize("settings", [
    SpindleSettings(ripple_pct=1.0, ripple_freq_hz=10.0, speed_error_pct=-1.5),
    SpindleSettings(sag_rpm_per_n_m=30.0, accel_rpm_per_s=800.0), SpindleSettings()])
def test_the_c_spindle_rounds_exactly_like_the_numpy_statement_of_the_model(settings):
    rng = np.random.default_rng(5)
    dt = 0.0002
    model = SpindleModel(settings, dt, rpm0=300.0)
    drive, angle, ticks = 300.0, 0.0, 0
    for k in range(16):               # steps, reversals and G96-like ramps, chunk by chunk
        n = int(rng.integers(1, 700))
        cmd = float(rng.uniform(-3500, 3500)) if k % 2 else rng.uniform(0, 200, n).cumsum() % 3000
        torque = rng.uniform(0, 20, n)
        run = model.advance(cmd, n, torque_n_m=torque)
        want = _numpy_model(settings, dt, drive, angle, ticks, cmd, n, torque)
        for got, exp in zip((run.time_s, run.rpm, run.angle_rev, run.drive_rpm), want):
            assert np.array_equal(got, exp)
        drive, angle, ticks = float(want[3][-1]), float(want[2][-1]), ticks + n
