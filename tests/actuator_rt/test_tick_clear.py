"""What the daemon and the live run need of the tick: clearing after a sensor fault (bumpless),
the host abort as its own fault, configuring at a set-point, changing the link timeout, the
repetitive feedforward learning only while a profile is on (as the dry run).

C (``rt.RealTimeLoop``) and the Python reference (``reference_tick.ReferenceLoop``) are run on
the same inputs through the same clears and must agree as in ``test_tick.py`` (1e-9 relative).
"""

import numpy as np
import pytest

from actuator_rt.reference import tick as ref
from actuator_rt import rt
from actuator_rt.actuator_config import ActuatorConfig, ControllerConfig
from actuator_rt.design import design_all
from actuator_rt.encoder_sim import EncoderSpec, encode, spindle_angle_rev
from actuator_rt.nonlinear_plant import NonlinearPlant
from actuator_rt.reference.supervisor import Fault, SafeState
from actuator_rt.schedule import Offset, PhaseSchedule, ProfileOn
from spindle_sync.config import load_config
from tests.actuator_rt.conftest import configured_loop

DT_S = 0.0002
CPR = 16384
SEED = 7




@pytest.fixture(scope="module")
def designs(lathe):
    return design_all(lathe, load_config("controllers", "lathe", ControllerConfig),
                      analyse_designs=False)


def _encoder(n, start_rev=0.3):
    angle = spindle_angle_rev(1280.0, DT_S, n, start_rev=start_rev)
    c, l, s = encode(EncoderSpec(lines=CPR // 4), angle)
    return {"encoder_count": c, "index_latch": l, "index_serial": s}


def _schedule():
    return PhaseSchedule((Offset(target_um=4.0, ramp_revs=1.0, sync_index=1),
                          ProfileOn(amplitude_pp_um=10.0, lobes=2, ramp_revs=1.0, sync_index=1)))


def _pair(designs, lathe, controller):
    lead = 0.0 if controller == "rst+zpetc" else 5 * DT_S     # the tick's own lead too
    loop = configured_loop(designs, lathe, controller, cpr=CPR, latency_lead_s=lead)
    loop.load_plant(NonlinearPlant(lathe, seed=SEED))
    r = ref.ReferenceLoop(loop.config_block.tolist())
    if controller == "pid":
        r.load_feedback(ref.KIND_PID, rt.pid_block_from_design(designs.pid).tolist())
    elif controller == "state-feedback":
        r.load_feedback(ref.KIND_SSF, rt.ssf_block_from_design(designs.state_feedback).tolist())
    else:
        r.load_feedback(ref.KIND_RST, rt.rst_block_from_design(designs.rst).tolist())
        if controller == "rst+zpetc":
            r.load_zpetc(rt.zpetc_block_from_design(designs.zpetc).tolist())
    return loop, r, NonlinearPlant(lathe, seed=SEED)


def _rel(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def _both(loop, refl, plant, part, **flags):
    """One chunk through C and Python; asserts they agree and returns the C trace."""
    c = loop.run_sil(**part, cnc_sync_index=1, **flags)
    n = len(part["encoder_count"])
    py = ref.run_loop_sil(refl, plant, part["encoder_count"], part["index_latch"],
                          part["index_serial"], [1] * n, [0.0] * n,
                          sensor_fault=flags.get("sensor_fault"),
                          host_abort=flags.get("host_abort"))
    for col in ("u_v", "position_um", "setpoint_um", "current_a"):
        assert _rel(getattr(c, col), py[col]) <= 1e-9, col
    for col in ("fault", "fault_mask", "done", "safe_state"):
        assert np.array_equal(getattr(c, col), np.asarray(py[col])), col
    return c


def _sensor_fault_then_clear(designs, lathe, controller, *, patch_reference=None):
    """A profile runs; the sensor fails (open-loop retract); it recovers; clear; a new schedule
    from the stand-off.  Returns the C traces of the three chunks."""
    n1, n2, n3 = 6000, 4000, 6000
    enc = _encoder(n1 + n2 + n3)
    parts = [{k: v[a:b] for k, v in enc.items()} for a, b in
             ((0, n1), (n1, n1 + n2), (n1 + n2, n1 + n2 + n3))]
    loop, refl, plant = _pair(designs, lathe, controller)
    if patch_reference is not None:
        patch_reference(refl)
    loop.load_schedule(_schedule())
    refl.load_schedule(_schedule())
    bad = np.zeros(n1, dtype=np.uint32)
    bad[4000:] = 1
    c1 = _both(loop, refl, plant, parts[0], sensor_fault=bad)
    c2 = _both(loop, refl, plant, parts[1])        # sensor back, still latched: safe, open loop
    loop.clear_faults()
    refl.clear_faults()
    again = PhaseSchedule((Offset(target_um=2.0, ramp_revs=2.0, sync_index=1),))
    loop.load_schedule(again)
    refl.load_schedule(again)
    c3 = _both(loop, refl, plant, parts[2])
    return c1, c2, c3


# the largest command change the amplifier can follow in one tick at the current limit
def _max_step_v(lathe):
    c_f = lathe.piezo.capacitance_nf * 1e-9
    return lathe.amplifier.current_limit_a * DT_S / c_f


@pytest.mark.parametrize("controller", ["pid", "rst", "rst+zpetc", "state-feedback"])
def test_clear_after_a_sensor_fault_is_bumpless(lathe, designs, controller):
    c1, c2, c3 = _sensor_fault_then_clear(designs, lathe, controller)
    assert c1.fault[3999] == 0 and c1.fault[4000] == Fault.SENSOR_RANGE
    assert np.all(c2.fault == Fault.SENSOR_RANGE) and c2.safe_state[-1] == SafeState.SAFE
    # after the clear: no fault at all (amplifier_current would trip on a command step) ...
    assert c3.fault.max() == 0, rt.fault_name(int(c3.fault.max()))
    # ... no step of the command at the clear, and the new schedule is played to its end
    first_step = abs(c3.u_v[0] - c2.u_v[-1])
    assert first_step < 0.5 * _max_step_v(lathe), first_step
    assert np.max(np.abs(np.diff(c3.u_v))) < _max_step_v(lathe)
    assert c3.setpoint_um[0] == pytest.approx(lathe.stroke.min_um, abs=1e-9)
    assert c3.setpoint_um[-1] == pytest.approx(2.0, abs=1e-9) and c3.done[-1] == 1
    assert c3.position_um[-1] == pytest.approx(2.0, abs=0.3)


def test_without_the_reinitialisation_the_clear_trips(lathe, designs):
    """The reference with init_at disabled: the RST law resumes from its memory of where the
    sensor went, steps the command and trips amplifier_current (what the fix prevents)."""
    def no_reinit(refl):
        refl.stage.init_at = lambda u, y, r: None

    with pytest.raises(AssertionError):
        _sensor_fault_then_clear(designs, lathe, "rst", patch_reference=no_reinit)
    # the reference alone shows the trip
    n = 16000
    enc = _encoder(n)
    _, refl, plant = _pair(designs, lathe, "rst")
    no_reinit(refl)
    refl.load_schedule(_schedule())
    bad = [1 if 4000 <= k < 6000 else 0 for k in range(6000)]
    ref.run_loop_sil(refl, plant, enc["encoder_count"][:10000], enc["index_latch"][:10000],
                     enc["index_serial"][:10000], [1] * 10000, [0.0] * 10000,
                     sensor_fault=bad + [0] * 4000)
    refl.clear_faults()
    refl.load_schedule(PhaseSchedule((Offset(target_um=2.0, ramp_revs=2.0, sync_index=1),)))
    py = ref.run_loop_sil(refl, plant, enc["encoder_count"][10000:], enc["index_latch"][10000:],
                          enc["index_serial"][10000:], [1] * 6000, [0.0] * 6000)
    assert Fault.AMPLIFIER_CURRENT in set(py["fault"])


@pytest.mark.parametrize("controller", ["rst+zpetc", "state-feedback"])
def test_host_abort_is_its_own_fault(lathe, designs, controller):
    n = 8000
    enc = _encoder(n)
    loop, refl, plant = _pair(designs, lathe, controller)
    loop.load_schedule(_schedule())
    refl.load_schedule(_schedule())
    abort = np.zeros(n, dtype=np.uint32)
    abort[3000:] = 1
    c = _both(loop, refl, plant, enc, host_abort=abort)
    assert c.fault[2999] == 0 and np.all(c.fault[3000:] == rt.FAULT_HOST_ABORT)
    assert loop.status["fault_name"] == "host_abort" == rt.fault_name(rt.FAULT_HOST_ABORT)
    mask = int(c.fault_mask[-1])
    assert mask & (1 << rt.FAULT_HOST_ABORT) and not mask & (1 << Fault.ESTOP)
    sp = c.setpoint_um[3000:]
    assert np.all(np.diff(sp) <= 0.0) and sp[-1] == lathe.stroke.min_um     # hold, retract
    assert c.done[-1] == 0
    loop.clear_faults()
    assert loop.status["fault"] == 0


@pytest.mark.parametrize("controller", ["rst", "rst+zpetc"])
def test_abort_and_clear_repeat_without_a_latched_stroke_fault(controller):
    """Abort, clear, abort, clear, ...: every clear returns to running, every abort to the
    host_abort safe state; the tool resting a few nm beyond the stand-off (the amplifier at its
    limit) never leaves a hold outside the stroke that the next clear refuses as stroke_limit
    (issue 12).  C and the Python reference agree through all of it.  The bundled actuator as
    shipped (hysteresis off): -500 V reaches the stand-off and the reading then rests beyond it."""
    lathe = load_config("actuators", "lathe", ActuatorConfig)
    designs = design_all(lathe, load_config("controllers", "lathe", ControllerConfig),
                         analyse_designs=False)
    n_run, n_abort, n_clear, rounds = 4000, 1500, 1500, 3
    enc = _encoder(n_run + rounds * (n_abort + n_clear))
    loop, refl, plant = _pair(designs, lathe, controller)
    sched = PhaseSchedule((Offset(target_um=5.0, ramp_revs=1.0, sync_index=1),))
    loop.load_schedule(sched)
    refl.load_schedule(sched)
    at = 0

    def chunk(n, **flags):
        nonlocal at
        part = {k: v[at:at + n] for k, v in enc.items()}
        at += n
        return _both(loop, refl, plant, part, **flags)

    chunk(n_run)
    crept = []
    for k in range(rounds):
        a = chunk(n_abort, host_abort=np.ones(n_abort, dtype=np.uint32))
        crept.append(float(a.sensor_um.min()) < lathe.stroke.min_um)   # noise or creep
        assert np.all(a.fault == rt.FAULT_HOST_ABORT) and a.safe_state[-1] == SafeState.SAFE, k
        assert np.all(a.setpoint_um >= lathe.stroke.min_um), k       # never beyond the stroke
        assert np.all(np.diff(a.setpoint_um) <= 0.0), k               # never toward the work
        loop.clear_faults()
        refl.clear_faults()
        c = chunk(n_clear)
        assert c.fault.max() == 0, (k, rt.fault_name(int(c.fault.max())))
        assert c.safe_state[-1] == SafeState.RUN
        assert c.setpoint_um[-1] == pytest.approx(lathe.stroke.min_um, abs=1e-9)
    assert any(crept), "the reading never went beyond the stand-off: the case is not exercised"


def test_a_real_estop_during_an_abort_stays_estop(lathe, designs):
    n = 4000
    enc = _encoder(n)
    loop, refl, plant = _pair(designs, lathe, "pid")
    estop = np.zeros(n, dtype=np.uint32)
    estop[1000:] = 1
    abort = np.zeros(n, dtype=np.uint32)
    abort[1000:] = 1
    c = loop.run_sil(**enc, estop=estop, host_abort=abort)
    py = ref.run_loop_sil(refl, plant, enc["encoder_count"], enc["index_latch"],
                          enc["index_serial"], [0] * n, [0.0] * n, estop=estop, host_abort=abort)
    assert np.array_equal(c.fault, np.asarray(py["fault"]))
    assert np.all(c.fault[1000:] == Fault.ESTOP)
    assert int(c.fault_mask[-1]) & (1 << Fault.ESTOP)


def test_configure_at_starts_where_the_tool_is_held(lathe, designs):
    """The set-point starts at the given value (the controller from rest: near 0 V, where the
    daemon allows a new configuration, the tool is near 0 um)."""
    n = 3000
    enc = _encoder(n)
    held_um = -0.3
    loop, _, _ = _pair(designs, lathe, "rst")
    loop.configure_at(held_um)
    refl = ref.ReferenceLoop(loop.config_block.tolist(), initial_um=held_um)
    refl.load_feedback(ref.KIND_RST, rt.rst_block_from_design(designs.rst).tolist())
    plant = NonlinearPlant(lathe, seed=SEED)
    sched = PhaseSchedule((Offset(target_um=0.0, ramp_revs=2.0, sync_index=1),))
    loop.load_schedule(sched)
    refl.load_schedule(sched)
    c = _both(loop, refl, plant, enc)
    assert c.setpoint_um[0] == held_um and c.fault.max() == 0
    assert c.setpoint_um[-1] == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError):
        loop.configure_at(float("nan"))
    assert loop.status["fault_name"] == "config"


def test_the_link_timeout_can_change_at_run_time(lathe, designs):
    n = 400
    enc = _encoder(n)
    loop, refl, plant = _pair(designs, lathe, "pid")
    loop.set_link_timeout_ticks(100)
    refl.set_link_timeout_ticks(100)
    silence = np.arange(n, dtype=np.uint32)
    c = loop.run_sil(**enc, ticks_since_host_msg=silence)
    py = [refl.tick(ref.TickIn(int(enc["encoder_count"][k]), int(enc["index_latch"][k]),
                               int(enc["index_serial"][k]), 0.0,
                               ticks_since_host_msg=int(silence[k]))).fault for k in range(n)]
    assert c.fault[100] == 0 and c.fault[101] == Fault.LINK_SILENCE
    assert py[100] == 0 and py[101] == Fault.LINK_SILENCE
    loop.clear_faults()
    loop.set_link_timeout_ticks(0)            # off: no trip however long the silence
    c = loop.run_sil(**enc, ticks_since_host_msg=silence + 10_000)
    assert c.fault.max() == 0


def test_repetitive_learns_only_while_a_profile_is_on(lathe, designs):
    """REP_LEARN_IN_PROFILE: the table stays empty through the offset, learns during the
    profile and is cleared once the profile has ramped out; C and Python alike."""
    from actuator_rt.schedule import ProfileOff
    rep = rt.RepetitiveFeedforward(n_bins=128, gain=0.3, smooth=0.05, leak=0.0, lead_ticks=5.0,
                                   limit=10.0)
    n = 12000
    enc = _encoder(n)
    loop = configured_loop(designs, lathe, "rst", cpr=CPR, repetitive=rep)
    loop.load_plant(NonlinearPlant(lathe, seed=SEED))
    loop.set_repetitive_mode(rt.REP_LEARN_IN_PROFILE)
    refl = ref.ReferenceLoop(loop.config_block.tolist())
    refl.load_feedback(ref.KIND_RST, rt.rst_block_from_design(designs.rst).tolist())
    refl.load_repetitive(rep.to_block().tolist())
    refl.set_repetitive_mode(ref.REP_LEARN_IN_PROFILE)
    plant = NonlinearPlant(lathe, seed=SEED)
    sched = PhaseSchedule((Offset(target_um=2.0, ramp_revs=1.0, sync_index=1),
                           ProfileOn(amplitude_pp_um=10.0, lobes=2, ramp_revs=1.0, sync_index=2),
                           ProfileOff(ramp_revs=1.0, sync_index=3)))
    loop.load_schedule(sched)
    refl.load_schedule(sched)
    sync = np.select([np.arange(n) < 2000, np.arange(n) < 8000], [1, 2], 3)
    tables = []
    for a, b in ((0, 2000), (2000, 8000), (8000, n)):
        part = {k: v[a:b] for k, v in enc.items()}
        c = loop.run_sil(**part, cnc_sync_index=sync[a:b])
        py = ref.run_loop_sil(refl, plant, part["encoder_count"], part["index_latch"],
                              part["index_serial"], sync[a:b], [0.0] * (b - a))
        for col in ("u_v", "position_um", "correction"):
            assert _rel(getattr(c, col), py[col]) <= 1e-9, col
        assert np.array_equal(loop.repetitive_table, np.asarray(refl.stage.rep.table))
        tables.append(loop.repetitive_table)
    assert np.all(tables[0] == 0.0)                    # the offset taught it nothing
    assert np.max(np.abs(tables[1])) > 0.1             # the profile did
    assert np.all(tables[2] == 0.0)                    # and it was forgotten after it
    with pytest.raises(ValueError):
        loop.set_repetitive_mode(5)
