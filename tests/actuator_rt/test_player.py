"""Schedule player: semantics on the Python reference, and the C player agreeing with it.

The C side (csrc/player.c with csrc/tests/test_player.c) is compiled here under ASan/UBSan.
"""

import math
import subprocess

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from actuator_rt.reference.player import ARMED, PENDING, Player, PlayerIn
from actuator_rt.schedule import (Offset, PhaseSchedule, ProfileOff, ProfileOn, Retract,
                                  ScheduleError, Wait)

DT_S = 0.0002
SPEED_RPS = 1280.0 / 60.0


@pytest.fixture(scope="module")
def c_player(sanitized_c_program):
    return sanitized_c_program("test_player", ["player.c", "tests/test_player.c"])


def _ticks(n, phase0=0.0, speed=SPEED_RPS, sync=lambda k: 1 << 20):
    return [PlayerIn(phase0 + k * speed * DT_S, speed, k * DT_S, sync(k)) for k in range(n)]


def _play(sched, ticks, initial_um=0.0):
    p = Player(sched, initial_um)
    return [p.eval(t) for t in ticks]


def test_offset_is_a_spiral_over_its_revolutions():
    sched = PhaseSchedule((Offset(target_um=-15.0, ramp_revs=1.5, sync_index=1),))
    ticks = _ticks(2000, phase0=0.3)
    out = _play(sched, ticks)
    for t, o in zip(ticks, out):
        u = min((t.phase_rev - 0.3) / 1.5, 1.0)
        assert o.setpoint_um == pytest.approx(-15.0 * u, abs=1e-12)
    assert out[-1].done and out[-1].op_index == 1


def test_profile_starts_at_the_next_index_and_follows_the_formula():
    # ellipse of thesis Sec 5.2: 30 um p-p, 2 lobes, at -15 um; R = 30 deg
    sched = PhaseSchedule((Offset(target_um=-15.0, ramp_revs=1.0, sync_index=1),
                           ProfileOn(amplitude_pp_um=30.0, lobes=2, phase_deg=30.0, ramp_revs=2.0,
                                     sync_index=2)))
    ticks = _ticks(3000, phase0=0.2, sync=lambda k: 1 if k < 300 else 2)  # M154 reached at 1.48 rev
    out = _play(sched, ticks)
    for t, o in zip(ticks, out):
        ph = t.phase_rev
        shape = 15.0 * math.cos(2 * math.pi * 2 * (ph - 30.0 / 360.0))
        gain = 0.0 if ph < 2.0 else min((ph - 2.0) / 2.0, 1.0)
        assert o.profile_um == pytest.approx(gain * shape, abs=1e-9)
        if 1.48 < ph < 2.0:
            assert o.op_state == ARMED
    crest = [o.setpoint_um for t, o in zip(ticks, out) if t.phase_rev > 4.0]
    assert max(crest) == pytest.approx(0.0, abs=0.02) and min(crest) == pytest.approx(-30.0, abs=0.02)


def test_profile_ramps_out():
    sched = PhaseSchedule((ProfileOn(amplitude_pp_um=10.0, lobes=1, ramp_revs=0.5, sync_index=0),
                           ProfileOff(ramp_revs=2.0, sync_index=1)))
    ticks = _ticks(4000, phase0=0.0, sync=lambda k: 0 if k < 600 else 1)
    out = _play(sched, ticks)
    start = next(t.phase_rev for t, o in zip(ticks, out) if o.op_index == 1 and o.op_state == 2)
    for t, o in zip(ticks, out):
        if t.phase_rev > start:
            gain = max(1.0 - (t.phase_rev - start) / 2.0, 0.0)
            assert o.profile_um == pytest.approx(gain * 5.0 * math.cos(2 * math.pi * t.phase_rev), abs=1e-9)
    assert out[-1].profile_um == 0.0 and out[-1].done


def test_retract_is_fast_monotone_and_cancels_the_profile():
    sched = PhaseSchedule((Offset(target_um=4.0, ramp_revs=0.5, sync_index=1),
                           ProfileOn(amplitude_pp_um=6.0, lobes=3, ramp_revs=0.5, sync_index=1),
                           Retract(retract_um=25.0, rate_um_per_s=20000.0, sync_index=2)))
    ticks = _ticks(1500, sync=lambda k: 1 if k < 700 else 2)
    out = _play(sched, ticks)
    sp = np.array([o.setpoint_um for o in out])
    after = sp[700:]   # the retract starts where the set-point is at tick 700
    assert np.all(np.diff(after) <= 1e-12), "moved toward the work"
    assert np.all(-np.diff(after) <= 20000.0 * DT_S + 1e-9)
    assert after[-1] == -25.0 and out[-1].profile_um == 0.0 and out[-1].done


def test_wait_reports_done_until_the_cnc_moves_on():
    sched = PhaseSchedule((Offset(target_um=2.0, ramp_revs=1.0, sync_index=1), Wait(sync_index=2),
                           Offset(target_um=0.0, ramp_revs=1.0, sync_index=3)))
    p = Player(sched)
    seq = [(0.0, 1), (0.5, 1), (1.0, 1), (1.2, 2), (1.4, 2), (1.5, 3)]
    done = [p.eval(PlayerIn(ph, SPEED_RPS, 0.0, s)).done for ph, s in seq]
    assert done == [False, False, False, True, True, False]


def test_nothing_starts_without_a_valid_phase():
    sched = PhaseSchedule((Offset(target_um=2.0, ramp_revs=1.0),))
    p = Player(sched, initial_um=-1.0)
    o = p.eval(PlayerIn(5.0, SPEED_RPS, 0.0, 0, phase_valid=False))
    assert o.setpoint_um == -1.0 and o.op_state == PENDING


def test_backward_rotation_runs_the_ramps_and_aligns_to_the_previous_index():
    sched = PhaseSchedule((Offset(target_um=-6.0, ramp_revs=1.0),
                           ProfileOn(amplitude_pp_um=2.0, lobes=1, ramp_revs=1.0)))
    ticks = _ticks(2000, phase0=0.5, speed=-SPEED_RPS)
    out = _play(sched, ticks)
    assert out[-1].base_um == -6.0
    for t, o in zip(ticks, out):
        if t.phase_rev > -1.0:   # the profile waits for the index at -1 (0.5 -> -0.5 -> -1)
            assert o.profile_um == 0.0
    assert out[-1].op_index == 2


def test_preview_is_what_comes_next():
    sched = PhaseSchedule((Offset(target_um=-3.0, ramp_revs=0.3),
                           ProfileOn(amplitude_pp_um=6.0, lobes=2, phase_deg=10.0, ramp_revs=0.4),
                           ProfileOff(ramp_revs=0.4), Retract(retract_um=10.0, rate_um_per_s=5000.0)))
    ticks = _ticks(900, phase0=0.05)
    p = Player(sched)
    for k, t in enumerate(ticks[:-40]):
        p.eval(t)
        ahead = p.preview(t, DT_S, 40)
        assert len(ahead) == 32
        q = p.copy()
        for j, f in enumerate(ticks[k + 1:k + 33]):
            assert q.eval(f).setpoint_um == pytest.approx(ahead[j], abs=1e-9)


def test_c_selftests_pass(c_player):
    res = subprocess.run([str(c_player)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr


def _compare(exe, sched, ticks, n_preview, initial_um=0.0, abs_um=1e-12):
    lines = [sched.to_bytes().hex() + f" {initial_um!r}"]
    p = Player(sched, initial_um)
    expected = []
    for t in ticks:
        lines.append(f"{t.phase_rev!r} {t.speed_rps!r} {t.t_s!r} {t.cnc_sync_index} {int(t.phase_valid)} "
                     f"{n_preview} {DT_S!r} {t.z_mm!r}")
        o = p.eval(t)
        expected.append((o, p.preview(t, DT_S, n_preview)))
    res = subprocess.run([str(exe), "--dump"], input="\n".join(lines) + "\n", capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    out = res.stdout.splitlines()
    assert out[0] == "init 0 0"
    assert len(out) == len(ticks) + 1
    for row, (o, prev) in zip(out[1:], expected):
        f = row.split()
        assert (int(f[3]), int(f[4]), int(f[5]), int(f[6])) == (o.op_index, o.op_state, int(o.done), o.error)
        got = [float(v) for v in f[:3]] + [float(v) for v in f[7:]]
        want = [o.setpoint_um, o.base_um, o.profile_um] + prev
        assert len(got) == len(want)
        for g, w in zip(got, want):
            assert g == pytest.approx(w, abs=abs_um, rel=0)


def test_c_agrees_with_reference(c_player):
    sched = PhaseSchedule((Offset(target_um=-15.0, ramp_revs=1.0, sync_index=1),
                           ProfileOn(amplitude_pp_um=30.0, lobes=2, phase_deg=12.5, ramp_revs=1.0, sync_index=2),
                           Offset(target_um=-10.0, ramp_revs=0.7, sync_index=3),
                           ProfileOff(ramp_revs=1.3, sync_index=4, align_index=True),
                           Wait(timeout_s=5.0, sync_index=5),
                           ProfileOn(amplitude_pp_um=4.0, lobes=3, ramp_revs=0.5, sync_index=6),
                           Retract(retract_um=25.0, rate_um_per_s=15000.0, sync_index=7)))
    n = 6000
    t = np.arange(n) * DT_S
    speed = SPEED_RPS * (1.0 + 0.02 * np.sin(2 * np.pi * 5.0 * t))
    phase = 0.37 + np.cumsum(speed) * DT_S
    sync = np.minimum(1 + np.arange(n) // 700, 7)
    ticks = [PlayerIn(float(phase[k]), float(speed[k]), float(t[k]), int(sync[k]),
                      phase_valid=not (3000 <= k < 3010)) for k in range(n)]
    _compare(c_player, sched, ticks, 8)


_op = st.one_of(
    st.builds(Offset, target_um=st.floats(-30, 30), ramp_revs=st.floats(0.05, 3),
              sync_index=st.integers(0, 3), align_index=st.booleans()),
    st.builds(ProfileOn, amplitude_pp_um=st.floats(0, 30), lobes=st.integers(1, 5),
              phase_deg=st.floats(-360, 360), ramp_revs=st.floats(0.05, 3), sync_index=st.integers(0, 3)),
    st.builds(ProfileOff, ramp_revs=st.floats(0.05, 3), sync_index=st.integers(0, 3),
              align_index=st.booleans()),
    st.builds(Retract, retract_um=st.floats(0, 30), rate_um_per_s=st.floats(1e3, 4e4),
              sync_index=st.integers(0, 3)),
    st.builds(Wait, sync_index=st.integers(0, 3)))


def _legal(ops):
    """Keeps the ops a valid schedule admits: sync rising, profile on/off alternating."""
    kept, profile, sync, after_wait = [], False, 0, None
    for op in ops:
        if isinstance(op, ProfileOn) and profile or isinstance(op, ProfileOff) and not profile:
            continue
        s = max(sync, op.sync_index) if after_wait is None else max(sync, after_wait + 1, op.sync_index)
        op = type(op)(**{**op.__dict__, "sync_index": s})
        profile = isinstance(op, ProfileOn) or (profile and not isinstance(op, (ProfileOff, Retract)))
        after_wait = s if isinstance(op, Wait) else None
        sync = s
        kept.append(op)
    return PhaseSchedule(tuple(kept))


@settings(max_examples=15, deadline=None)
@given(ops=st.lists(_op, min_size=1, max_size=8), rpm=st.sampled_from([1280.0, -600.0, 300.0]),
       initial_um=st.floats(-10, 10))
def test_c_agrees_with_reference_on_random_schedules(c_player, ops, rpm, initial_um):
    sched = _legal(ops)
    speed = rpm / 60.0
    ticks = [PlayerIn(0.11 + k * speed * DT_S, speed, k * DT_S, min(k // 250, 12)) for k in range(3000)]
    _compare(c_player, sched, ticks, 4, initial_um)


def test_invalid_schedule_is_refused_by_both(c_player):
    with pytest.raises(ScheduleError):
        PhaseSchedule((ProfileOff(),))
    blob = PhaseSchedule((Offset(target_um=1.0),)).to_bytes()
    bad = blob[:12] + (3).to_bytes(4, "little") + blob[16:]   # kind 3 = ProfileOff while off
    res = subprocess.run([str(c_player), "--unpack"], input=bad.hex() + "\n", capture_output=True,
                         text=True, timeout=60)
    assert res.stdout.split() == ["5", "0"]   # PT_SCHED_ERR_ORDER at op 0


# ---- profile series (M156): the C evaluator against the direct-sum reference -----------------

def _rounded_hexagon_um(theta_rev, corner=0.18):
    """Depth of a hexagon with rounded corners inscribed in the turned circle, um (a shape with
    a wide spectrum: the test of the Clenshaw sum at many harmonics)."""
    apothem = np.cos(np.pi / 6.0)
    local = (theta_rev * 6.0) % 1.0 - 0.5
    flat = apothem / np.cos(2 * np.pi * local / 6.0)
    r = np.minimum(flat, 1.0 - corner * (1.0 - apothem) + 0.0 * local)
    return 40.0 * (1.0 - r)


def _grid_tables():
    """Two tables: a 1-degree rounded hexagon whose depth grows between 2 stations (180
    harmonics), and a 5-degree barrel oval with a 3-lobe ripple at 8 stations."""
    from actuator_rt.profile_series import series_from_table
    a = np.arange(360) / 360.0
    hexagon = series_from_table([-10.0, 25.0], [_rounded_hexagon_um(a), 1.5 * _rounded_hexagon_um(a) - 3.0])
    b = np.arange(72) / 72.0
    z = np.array([-60.0, -52.0, -40.0, -31.0, -20.0, -12.5, -5.0, 0.0])
    barrel = series_from_table(z, [(10.0 + 0.004 * (zk + 30.0) ** 2) * np.cos(4 * np.pi * b)
                                   + 2.0 * np.sin(6 * np.pi * (b - 0.1)) for zk in z])
    return {"hexagon": hexagon, "barrel": barrel}


@pytest.mark.parametrize("name", ["hexagon", "barrel"])
def test_c_series_equals_the_reference_over_the_angle_z_grid(c_player, name):
    """Acceptance (issue 15): the C evaluation of a table equals the Python reference at 1e-9 um
    over the whole angle/Z grid (every 0.1 deg; the knots, between them and beyond both ends)."""
    from actuator_rt.reference.profile import eval_series
    from actuator_rt.schedule import TableOn
    series = _grid_tables()[name]
    knots = np.array(series.z_mm)
    mids = np.concatenate([np.linspace(lo, hi, 6)[1:-1] for lo, hi in zip(knots, knots[1:])])
    z_grid = np.concatenate([[knots[0] - 7.0], knots, mids, [knots[-1] + 3.0]])
    theta = np.arange(3600) / 3600.0
    sched = PhaseSchedule((TableOn(series=series, ramp_revs=1.0),))
    lines = [sched.to_bytes().hex()]
    for z in z_grid:
        lines += [f"{float(t)!r} {float(z)!r}" for t in theta]
    res = subprocess.run([str(c_player), "--series"], input="\n".join(lines) + "\n",
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    got = np.array(res.stdout.split(), dtype=float).reshape(z_grid.size, theta.size)
    want = np.array([eval_series(series, theta, z) for z in z_grid])
    worst = float(np.max(np.abs(got - want)))
    print(f"{name}: {series.harmonics} harmonics, {len(series.z_mm)} knots, "
          f"{want.size} grid points, worst |C - reference| = {worst:.2e} um")
    assert worst <= 1e-9
    assert float(np.ptp(want)) > 5.0   # a shape, not zeros


def test_c_player_agrees_with_reference_on_a_table_along_z(c_player):
    """The M156 op played in C (ramp in, Z moving, preview, M155, a retract from inside the
    table) equals the reference player at 1e-9 um."""
    from actuator_rt.schedule import TableOn
    series = _grid_tables()["barrel"]
    sched = PhaseSchedule((Offset(target_um=-20.0, ramp_revs=0.5, sync_index=1),
                           TableOn(series=series, phase_deg=17.0, ramp_revs=1.5, sync_index=1),
                           ProfileOff(ramp_revs=0.5, sync_index=2),
                           TableOn(series=series, ramp_revs=0.3, sync_index=3),
                           Retract(retract_um=25.0, rate_um_per_s=15000.0, sync_index=4)))
    n = 5000
    t = np.arange(n) * DT_S
    ticks = [PlayerIn(0.2 + SPEED_RPS * float(t[k]), SPEED_RPS, float(t[k]), 1 + int(k >= 2500) + int(k >= 3300)
                      + int(k >= 4400), z_mm=-65.0 + 70.0 * k / n) for k in range(n)]
    _compare(c_player, sched, ticks, 4, abs_um=1e-9)


def test_extension_player_follows_z_like_the_reference():
    """The extension (what the dry run's ideal and a live replay use) takes Z per tick."""
    from actuator_rt.reference.profile import eval_series
    from actuator_rt.rt import SchedulePlayer
    from actuator_rt.schedule import TableOn
    series = _grid_tables()["barrel"]
    sched = PhaseSchedule((TableOn(series=series, ramp_revs=0.25, sync_index=0),))
    n = 4000
    phase = 0.6 + SPEED_RPS * np.arange(n) * DT_S
    z = np.linspace(-70.0, 10.0, n)
    out = SchedulePlayer(sched).run(phase, SPEED_RPS, np.arange(n) * DT_S, 0, 1, z)
    on = phase >= 1.25
    want = np.array([float(eval_series(series, p, zk)) for p, zk in zip(phase[on], z[on])])
    assert np.max(np.abs(out.profile_um[on] - want)) <= 1e-9
    assert np.all(out.gain[on] == 1.0)


def test_m154_schedules_pack_as_before_and_a_table_as_version_2():
    from actuator_rt.profile_series import series_from_harmonics
    from actuator_rt.schedule import TableOn
    m154 = PhaseSchedule((ProfileOn(amplitude_pp_um=30.0, lobes=2, sync_index=1),))
    blob = m154.to_bytes()
    assert blob[4:6] == b"\x01\x00" and blob[8:12] == bytes(4) and len(blob) == 12 + 64
    s = series_from_harmonics([(2, 30.0, 0.0)])
    table = PhaseSchedule((TableOn(series=s, sync_index=1), ProfileOff(sync_index=2),
                           TableOn(series=s, sync_index=3)))
    blob = table.to_bytes()
    assert blob[4:6] == b"\x02\x00" and len(blob) == 12 + 3 * 64 + 8 * len(s.block())  # one block, shared
    assert PhaseSchedule.from_bytes(blob) == table
    # the same shape by M154 and by M156 plays the same set-point
    ph = 0.3 + np.arange(3000) * SPEED_RPS * DT_S
    ticks = [PlayerIn(float(p), SPEED_RPS, k * DT_S, 1) for k, p in enumerate(ph)]
    a = _play(m154, ticks)
    b = _play(PhaseSchedule((TableOn(series=s, sync_index=1),)), ticks)
    assert max(abs(x.setpoint_um - y.setpoint_um) for x, y in zip(a, b)) < 1e-12


def test_bad_series_block_is_refused_by_both(c_player):
    import struct
    from actuator_rt.profile_series import series_from_harmonics
    from actuator_rt.schedule import ScheduleStatus, TableOn
    blob = PhaseSchedule((TableOn(series=series_from_harmonics([(3, 5.0, 0.0)])),)).to_bytes()
    pool_at = 12 + 64
    bad = blob[:pool_at] + struct.pack("<d", 0.0) + blob[pool_at + 8:]    # 0 harmonics
    with pytest.raises(ScheduleError) as err:
        PhaseSchedule.from_bytes(bad)
    assert err.value.status == ScheduleStatus.VALUE and err.value.op == 0
    short = blob[:8] + struct.pack("<I", 3) + blob[12:pool_at + 24]       # pool cut to 3 doubles
    with pytest.raises(ScheduleError) as err2:
        PhaseSchedule.from_bytes(short)
    assert err2.value.status == ScheduleStatus.VALUE
    res = subprocess.run([str(c_player), "--unpack"], input=f"{bad.hex()}\n{short.hex()}\n",
                         capture_output=True, text=True, timeout=60)
    assert res.stdout.split() == ["4", "0", "4", "0"]
