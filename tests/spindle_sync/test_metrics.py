"""Dry-run metrics: amplifier replay, phase error per revolution, op windows, hold."""

import numpy as np
import pytest

from actuator_rt.actuator_config import ActuatorConfig
from actuator_rt.nonlinear_plant import NonlinearPlant
from actuator_rt.schedule import Offset, PhaseSchedule, ProfileOff, ProfileOn
from spindle_sync.config import load_config
from spindle_sync.metrics import amplifier_replay, op_windows, phase_error_by_rev

LATHE = load_config("actuators", "lathe", ActuatorConfig)


@pytest.mark.parametrize("step_v", [5.0, 30.0, 120.0])
def test_amplifier_replay_is_the_plants_amplifier(step_v):
    rng = np.random.default_rng(7)
    u = np.clip(np.cumsum(rng.normal(0.0, step_v, 20_000)), -650.0, 650.0)
    plant = NonlinearPlant(LATHE)
    ref = plant.run(u)
    amp = LATHE.amplifier
    v, i, limited = amplifier_replay(u, 0.0, dt_s=LATHE.plant.dt_s,
                                     limits=(amp.voltage_min_v, amp.voltage_max_v),
                                     current_limit_a=amp.current_limit_a,
                                     c0_f=LATHE.piezo.capacitance_nf * 1e-9,
                                     c_rise_per_v=LATHE.piezo.capacitance_rise_per_v,
                                     bias_v=amp.bias_v)
    assert np.array_equal(v, ref.amp_voltage_v)
    assert np.max(np.abs(i - ref.current_a)) < 1e-12
    assert np.array_equal(limited, ref.voltage_saturated | ref.current_saturated)
    assert np.max(np.abs(i)) <= amp.current_limit_a * (1 + 1e-9)


def test_a_command_held_at_the_rail_is_limited():
    """The controllers clamp their command to the amplifier's range, so a loop that asks for
    more than the range sends the rail itself: those ticks are limited (a crest cut short)."""
    amp = LATHE.amplifier
    u = np.array([0.0, 200.0, amp.voltage_max_v, amp.voltage_max_v, 300.0, amp.voltage_min_v])
    _, _, limited = amplifier_replay(u, 0.0, dt_s=1.0, limits=(amp.voltage_min_v, amp.voltage_max_v),
                                     current_limit_a=amp.current_limit_a,
                                     c0_f=LATHE.piezo.capacitance_nf * 1e-9,
                                     c_rise_per_v=LATHE.piezo.capacitance_rise_per_v,
                                     bias_v=amp.bias_v)
    assert limited.tolist() == [False, False, True, True, False, True]


@pytest.mark.parametrize("lag_deg, lobes", [(0.3, 2), (-4.0, 1), (25.0, 3)])
def test_phase_error_per_revolution_measures_a_known_lag(lag_deg, lobes):
    th = np.arange(0.0, 12.0, 1.0 / 234.0)                     # 234 ticks per revolution
    ideal = 5.0 + 15.0 * np.cos(lobes * 2 * np.pi * th)
    cut = 5.0 + 15.0 * np.cos(lobes * (2 * np.pi * th - np.deg2rad(lag_deg)))
    revs, err = phase_error_by_rev(th, cut, ideal, lobes, np.ones(th.size, bool))
    assert len(revs) >= 11
    assert err == pytest.approx(np.full(len(err), lag_deg), abs=1e-6)


def test_phase_error_keeps_growing_past_half_a_lobe():
    th = np.arange(0.0, 40.0, 1.0 / 300.0)
    drift_deg = 3.6 * th                                       # 1 % slow: 3.6 deg per revolution
    ideal = np.cos(2 * 2 * np.pi * th)
    cut = np.cos(2 * (2 * np.pi * th - np.deg2rad(drift_deg)))
    _, err = phase_error_by_rev(th, cut, ideal, 2, np.ones(th.size, bool))
    assert err[-1] > 130.0 and np.all(np.diff(err) > 0)         # unwrapped beyond +-90 deg


def test_a_profile_window_lasts_until_the_op_that_ends_it():
    recs = PhaseSchedule((Offset(target_um=0.0, sync_index=1),
                          ProfileOn(amplitude_pp_um=10.0, sync_index=2),
                          Offset(target_um=2.0, sync_index=3),
                          ProfileOff(sync_index=4))).records()
    active = np.array([-1, 0, 0, 1, 1, 2, 2, 3, 3])
    w = op_windows(active, recs)
    assert w[1].tolist() == [False, False, False, True, True, True, True, False, False]
    assert w[2].tolist() == [False] * 5 + [True, True, False, False]
