"""Tests of csrc/cnc_motion.c (``_rtcore.move_run``, ``move_points``): the mock CNC's motion
along one move with the spindle alongside, against a NumPy statement of the same model.

The oracle below is the mock CNC's motion as it was written in NumPy before it moved to C: a
constant path speed ``s = s0 + v dt k``, a feed per revolution ``s = s0 + cumsum(v) dt`` with
``v = min(f |rpm| / 60, v_max)`` under a held command.  Those modes must round exactly alike.
Under G96 with a feed per revolution each tick's command is the surface speed at the diameter
that tick lands on (a fixed point): asserted as that property.
"""

import math

import numpy as np
import pytest

from actuator_rt import _rtcore
from spindle_sync.spindle import SpeedCommand, SpindleModel, SpindleSettings

DT_S = 0.0002


def _line(start, end):
    (sx, sz), (ex, ez) = start, end
    return (float(sx), float(sz), float(ex), float(ez), math.hypot(ex - sx, ez - sz), 0, 0,
            0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def _arc(centre, r0, r1, a0, sweep, clockwise):
    cx, cz = centre
    a1 = a0 - sweep if clockwise else a0 + sweep
    start = (cx + r0 * math.sin(a0), cz + r0 * math.cos(a0))
    end = (cx + r1 * math.sin(a1), cz + r1 * math.cos(a1))
    length = 0.5 * (r0 + r1) * sweep
    return (start[0], start[1], end[0], end[1], length, 1, int(clockwise), cx, cz, r0, r1, a0,
            sweep)


def _points(path, s):
    """NumPy statement of the path's formula."""
    x0, z0, x1, z1, length, arc, cw, cx, cz, r0, r1, a0, sweep = path
    frac = s / length
    if not arc:
        return x0 + frac * (x1 - x0), z0 + frac * (z1 - z0)
    a = a0 - frac * sweep if cw else a0 + frac * sweep
    r = r0 + frac * (r1 - r0)
    return cx + r * np.sin(a), cz + r * np.cos(a)


def _run(path, rate, spindle, *, s_done=0.0, x_now=None, last_rpm=0.0, n=3000, torque=0.0):
    out = {k: np.full(n, np.nan) for k in ("x", "z", "speed", "cmd", "rpm", "angle")}
    k, s_done, finished, state = _rtcore.move_run(
        path, rate, spindle.c_config, spindle.c_state, s_done,
        path[0] if x_now is None else x_now, last_rpm,
        np.ascontiguousarray(torque, dtype=np.float64).reshape(-1),
        out["x"], out["z"], out["speed"], out["cmd"], out["rpm"], out["angle"])
    return k, s_done, finished, state, {key: v[:k] for key, v in out.items()}


def _oracle_constant(path, v, command, spindle, s_done, n):
    """The constant-speed modes as the mock CNC computed them in NumPy."""
    length = path[4]
    k_need = max(1, math.ceil((length - s_done) / (v * DT_S) - 1e-9))
    k = min(n, k_need)
    s = np.minimum(s_done + v * DT_S * np.arange(1, k + 1), length)
    x, z = _points(path, s)
    if k == k_need:
        x[-1], z[-1] = path[2], path[3]
    cmd = command.rpm(2.0 * np.abs(x)) if command.mode == "G96" else float(command.rpm(0.0))
    run = spindle.advance(cmd, k)
    return k, x, z, np.broadcast_to(cmd, (k,)), run


def _oracle_per_rev(path, feed, vmax, command, spindle, s_done, x_now, n):
    """A feed per revolution under a held command, as the mock CNC computed it in NumPy."""
    length = path[4]
    cmd = float(command.rpm(2.0 * abs(x_now)))
    trial = SpindleModel(spindle.settings, DT_S)
    trial.take_state(spindle.c_state)
    rpm = trial.advance(cmd, n).rpm
    s = s_done + np.cumsum(np.minimum(feed * np.abs(rpm) / 60.0, vmax)) * DT_S
    k = min(n, int(np.searchsorted(s, length - 1e-12)) + 1)
    run = spindle.advance(cmd, k)
    v = np.minimum(feed * np.abs(run.rpm) / 60.0, vmax)
    s = s_done + np.cumsum(v) * DT_S
    x, z = _points(path, np.minimum(s, length))
    if s[-1] >= length - 1e-12:
        x[-1], z[-1] = path[2], path[3]
    return k, x, z, v, run


PATHS = {
    "plunge": _line((60.0, -1.0), (57.5, -1.0)),
    "along Z": _line((57.5, 0.0), (57.5, -6.0)),
    "taper": _line((50.0, 0.0), (52.0, -3.0)),
    "arc cw": _arc((40.0, -5.0), 3.0, 3.0, 0.3, 1.2, True),
    "arc ccw, spiral": _arc((40.0, -5.0), 3.0, 2.5, -0.4, 2.0, False),
}


@pytest.mark.parametrize("name", PATHS)
@pytest.mark.parametrize("mode", ["G97", "G96"])
def test_a_constant_path_speed_rounds_like_the_numpy_statement(name, mode):
    path = PATHS[name]
    command = SpeedCommand(max_rpm=3000.0).g97(900.0) if mode == "G97" else \
        SpeedCommand(max_rpm=3000.0).g96(150.0, clamp_rpm=2500.0)
    settings = SpindleSettings(accel_rpm_per_s=400.0, max_rpm=3000.0, speed_error_pct=0.5)
    for s_done, n in ((0.0, 4000), (0.3, 700), (path[4] - 1e-3, 50)):
        ours, theirs = SpindleModel(settings, DT_S, rpm0=850.0), SpindleModel(settings, DT_S, rpm0=850.0)
        v = 2.5   # mm/s
        k, s_after, finished, state, out = _run(path, (0, v, 0.0, 50.0) + command.c_terms(), ours,
                                                s_done=s_done, n=n)
        k0, x, z, cmd, run = _oracle_constant(path, v, command, theirs, s_done, n)
        assert k == k0
        assert finished == (s_done + v * DT_S * k >= path[4] - 1e-9 or k < n)
        for got, want in ((out["x"], x), (out["z"], z), (out["cmd"], cmd), (out["rpm"], run.rpm),
                          (out["angle"], run.angle_rev)):
            np.testing.assert_array_equal(got, want)
        assert np.all(out["speed"] == v)
        assert state == theirs.c_state
        assert s_after == min(s_done + v * DT_S * k, path[4])


@pytest.mark.parametrize("name", PATHS)
def test_a_feed_per_revolution_under_g97_rounds_like_the_numpy_statement(name):
    path = PATHS[name]
    command = SpeedCommand(max_rpm=3000.0).g97(1200.0)
    settings = SpindleSettings(accel_rpm_per_s=300.0, max_rpm=3000.0, ripple_pct=1.0,
                               ripple_freq_hz=7.0)
    for rpm0, n in ((1200.0, 40_000), (600.0, 2000)):     # at speed to the end; ramping
        ours, theirs = SpindleModel(settings, DT_S, rpm0=rpm0), SpindleModel(settings, DT_S, rpm0=rpm0)
        k, s_after, finished, state, out = _run(path, (1, 0.0, 0.08, 40.0) + command.c_terms(),
                                                ours, last_rpm=rpm0, n=n)
        k0, x, z, v, run = _oracle_per_rev(path, 0.08, 40.0, command, theirs, 0.0, path[0], n)
        assert k == k0
        for got, want in ((out["x"], x), (out["z"], z), (out["speed"], v), (out["rpm"], run.rpm),
                          (out["angle"], run.angle_rev)):
            np.testing.assert_array_equal(got, want)
        assert np.all(out["cmd"] == 1200.0)
        assert state == theirs.c_state
        assert finished == (k < n)


def test_a_g96_feed_per_revolution_commands_the_surface_speed_where_each_tick_lands():
    """A facing cut inward under G96 180 m/min D2500 at 0.1 mm/rev, the drive rate limited:
    every tick's command is the surface speed at the diameter the tick ends at (the speed
    depends on the diameter, the diameter on the distance fed by that speed)."""
    path = _line((40.0, 0.0), (5.0, 0.0))
    command = SpeedCommand(max_rpm=3000.0).g96(180.0, clamp_rpm=2500.0)
    settings = SpindleSettings(accel_rpm_per_s=2000.0, max_rpm=3000.0)
    start = float(command.rpm(80.0))
    spindle = SpindleModel(settings, DT_S, rpm0=start)
    k, s_after, finished, state, out = _run(path, (1, 0.0, 0.1, 40.0) + command.c_terms(),
                                            spindle, last_rpm=start, n=400_000)
    assert finished and s_after == path[4] and out["x"][-1] == 5.0
    cmd_there = command.rpm(2.0 * np.abs(out["x"][:-1]))
    # the fixed point settles to 1e-9 mm; d(rpm)/dx is at most 2 V 1000 / (pi d^2) here
    slope = 2 * 180_000 / (math.pi * (2 * 5.0) ** 2) * 2
    np.testing.assert_allclose(out["cmd"][:-1], cmd_there, rtol=0, atol=slope * 2e-9)
    # and the feed is what the spindle turned: 0.1 mm per revolution of the actual speed
    np.testing.assert_array_equal(out["speed"], np.minimum(0.1 * np.abs(out["rpm"]) / 60.0, 40.0))
    np.testing.assert_allclose(np.cumsum(out["speed"])[-2] * DT_S, path[4], atol=0.1 * 2600 / 60 * DT_S)
    # the command reaches the clamp where 180 m/min needs more than 2500 rpm (d < 22.9 mm)
    x_clamp = 0.5 * 180_000 / (math.pi * 2500.0)
    assert np.all(out["cmd"][out["x"] < x_clamp - 0.01] == 2500.0)
    assert np.all(out["cmd"][out["x"] > x_clamp + 0.01] < 2500.0)


def test_the_g96_move_is_the_same_however_it_is_chunked():
    path = _line((30.0, 0.0), (20.0, -0.5))
    command = SpeedCommand(max_rpm=3000.0).g96(120.0)
    settings = SpindleSettings(accel_rpm_per_s=1000.0, max_rpm=3000.0)
    whole = SpindleModel(settings, DT_S, rpm0=900.0)
    k, _, finished, _, ref = _run(path, (1, 0.0, 0.05, 40.0) + command.c_terms(), whole,
                                  last_rpm=900.0, n=200_000)
    assert finished
    pieces, spindle, s_done, last = [], SpindleModel(settings, DT_S, rpm0=900.0), 0.0, 900.0
    x_now = path[0]
    while True:
        kk, s_done, finished, state, out = _run(path, (1, 0.0, 0.05, 40.0) + command.c_terms(),
                                                spindle, s_done=s_done, x_now=x_now,
                                                last_rpm=last, n=777)
        spindle.take_state(state)
        pieces.append(out)
        last, x_now = out["rpm"][-1], out["x"][-1]
        if finished:
            break
    got = {key: np.concatenate([p[key] for p in pieces]) for key in ref}
    assert got["x"].size == k
    # a run restarts its sums at each call (as the drive's own chunks do): equal to rounding
    for key in ("x", "z", "cmd", "rpm"):
        np.testing.assert_allclose(got[key], ref[key], rtol=1e-12, atol=1e-9)


def test_move_points_is_the_path_formula_and_bad_paths_are_refused():
    for path in PATHS.values():
        s = np.linspace(0.0, path[4], 101)
        x, z = np.empty(101), np.empty(101)
        _rtcore.move_points(path, s, x, z)
        xo, zo = _points(path, s)
        np.testing.assert_array_equal(x, xo)
        np.testing.assert_array_equal(z, zo)
        assert x[-1] == pytest.approx(path[2], abs=1e-12) and z[-1] == pytest.approx(path[3], abs=1e-12)
    with pytest.raises(ValueError, match="length must be > 0"):
        _rtcore.move_points(_line((1.0, 0.0), (1.0, 0.0)), np.zeros(1), np.empty(1), np.empty(1))
    with pytest.raises(TypeError, match="path"):
        _rtcore.move_points((1.0, 2.0), np.zeros(1), np.empty(1), np.empty(1))
    spindle = SpindleModel(SpindleSettings(), DT_S)
    with pytest.raises(ValueError, match="constant speed"):
        _run(PATHS["plunge"], (0, 0.0, 0.0, 50.0, 0, 900.0, 3000.0), spindle)
    with pytest.raises(ValueError, match="torque_n_m"):
        _run(PATHS["plunge"], (0, 1.0, 0.0, 50.0, 0, 900.0, 3000.0), spindle, torque=[1.0, 2.0])
