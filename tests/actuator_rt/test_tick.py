"""The full real-time tick (``csrc/rt_tick.c`` through ``rt.RealTimeLoop``) against its reference.

Acceptance 1 of issue 4 for the full tick: for each controller the C loop (tracker -> player ->
supervisor -> controller -> clamp, closed around the C plant) and the plain-Python
``reference_tick.ReferenceLoop`` closed around ``NonlinearPlant`` agree to 1e-9 relative over
100,000 ticks with the non-linear lathe plant, sensor noise from a fixed seed, a force
disturbance and a real schedule (offset ramp, 2-lobe profile at 1,280 rpm on a 4,096 x 4 count
encoder, profile off, retract, wait).  "Relative" is against the signal's largest magnitude.
Also: the profile is phase-aligned to the index, and every fault reaches the safe state through
the whole tick.
"""

import math

import numpy as np
import pytest

from actuator_rt.reference import tick as ref
from actuator_rt import rt
from actuator_rt.actuator_config import ControllerConfig
from actuator_rt.design import design_all
from actuator_rt.encoder_sim import EncoderSpec, encode, spindle_angle_rev
from actuator_rt.nonlinear_plant import NonlinearPlant
from actuator_rt.reference.supervisor import Fault, SafeState, SupervisorConfig
from actuator_rt.reference.tracker import TrackerConfig
from actuator_rt.schedule import Offset, PhaseSchedule, ProfileOff, ProfileOn, Retract, Wait
from actuator_rt.setup import LAWS
from tests.actuator_rt.conftest import configured_loop
from spindle_sync.config import load_config

N_TICKS = 100_000
DT_S = 0.0002
RPM = 1280.0
LINES = 4096
CPR = 4 * LINES
SEED = 20240601
PROFILE_PHASE_DEG = 30.0
LOBES = 2
REP = rt.RepetitiveFeedforward(n_bins=256, gain=0.3, smooth=0.02, leak=0.0, lead_ticks=10.0,
                               limit=10.0)




@pytest.fixture(scope="module")
def designs(lathe):
    return design_all(lathe, load_config("controllers", "lathe", ControllerConfig),
                      analyse_designs=False)


def _schedule():
    """M150 P4 Q2, M154 P16 Q2 R30, M155, M151 P10, M159."""
    return PhaseSchedule((
        Offset(target_um=4.0, ramp_revs=2.0, sync_index=1),
        ProfileOn(amplitude_pp_um=16.0, lobes=LOBES, phase_deg=PROFILE_PHASE_DEG, ramp_revs=1.0,
                  sync_index=2),
        ProfileOff(ramp_revs=1.0, sync_index=3),
        Retract(retract_um=10.0, rate_um_per_s=3000.0, sync_index=4),
        Wait(timeout_s=10.0, sync_index=5),
    ))


def _inputs(n, *, ripple_frac=0.005, encoder=None):
    """Encoder of a 1,280 rpm spindle (+-0.5 % ripple at 5 Hz), CNC sync points, force."""
    angle = spindle_angle_rev(RPM, DT_S, n, ripple_frac=ripple_frac, ripple_hz=5.0, start_rev=0.3)
    c, l, s = encode(encoder or EncoderSpec(lines=LINES), angle)
    k = np.arange(n)
    sync = np.select([k < n // 5, k < n * 6 // 10, k < n * 8 // 10, k < n * 9 // 10],
                     [1, 2, 3, 4], 5)
    force = 10.0 * np.sin(2 * np.pi * angle) + np.where(k > n // 3, 15.0, 0.0)
    force[(k % 20000) == 777] += 60.0          # chip spikes
    return {"encoder_count": c, "index_latch": l, "index_serial": s, "cnc_sync_index": sync,
            "force_n": force}, angle


def _loop(designs, lathe, controller, repetitive=None):
    # the tick's own latency lead on the laws without a preview (5 ticks: the plant's delay + 1),
    # so these tests hold that mechanism too
    lead = 0.0 if controller == "rst+zpetc" else 5 * DT_S
    loop = configured_loop(designs, lathe, controller, cpr=CPR, repetitive=repetitive,
                           latency_lead_s=lead)
    loop.load_plant(NonlinearPlant(lathe, seed=SEED))
    loop.load_schedule(_schedule())
    return loop


def _reference(designs, loop, controller, repetitive=None):
    r = ref.ReferenceLoop(loop.config_block.tolist())
    if controller == "pid":
        r.load_feedback(ref.KIND_PID, rt.pid_block_from_design(designs.pid).tolist())
    elif controller == "state-feedback":
        r.load_feedback(ref.KIND_SSF, rt.ssf_block_from_design(designs.state_feedback).tolist())
    else:
        r.load_feedback(ref.KIND_RST, rt.rst_block_from_design(designs.rst).tolist())
        if controller == "rst+zpetc":
            r.load_zpetc(rt.zpetc_block_from_design(designs.zpetc).tolist())
    if repetitive is not None:
        r.load_repetitive(repetitive.to_block().tolist())
    r.load_schedule(_schedule())
    return r


def _rel(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


VARIANTS = [("rst+zpetc", None), ("rst", None), ("pid", None), ("state-feedback", None),
            ("state-feedback", REP)]


@pytest.fixture(scope="module")
def long_runs(lathe, designs):
    """C and Python full ticks over 100,000 ticks for every controller (computed once)."""
    inputs, angle = _inputs(N_TICKS)
    runs = {}
    for controller, rep in VARIANTS:
        loop = _loop(designs, lathe, controller, rep)
        c = loop.run_sil(**inputs)
        py = ref.run_loop_sil(_reference(designs, loop, controller, rep),
                              NonlinearPlant(lathe, seed=SEED), inputs["encoder_count"],
                              inputs["index_latch"], inputs["index_serial"],
                              inputs["cnc_sync_index"], inputs["force_n"])
        runs[controller + ("+repetitive" if rep else "")] = (loop, c, py)
    return runs, angle


@pytest.mark.parametrize("name", [c + ("+repetitive" if r else "") for c, r in VARIANTS])
def test_full_tick_c_matches_python_over_100k_ticks(long_runs, name):
    runs, _ = long_runs
    loop, c, py = runs[name]
    for col in ("u_v", "position_um", "sensor_um", "setpoint_um", "request_um", "phase_rev",
                "speed_rps", "current_a", "correction", "error_um"):
        assert _rel(getattr(c, col), py[col]) <= 1e-9, col
    for col in ("fault", "fault_mask", "done", "op_index", "op_state", "safe_state"):
        assert np.array_equal(getattr(c, col), np.asarray(py[col])), col
    # a real run: no fault, every op played, a closed loop tracking a profile with the plant
    assert c.fault.max() == 0
    assert c.op_index[-1] == 4 and c.done[-1] == 1
    assert np.max(c.setpoint_um) > 10.0 and np.min(c.setpoint_um) < -5.0
    tail = slice(N_TICKS // 10, None)
    assert np.corrcoef(c.setpoint_um[tail], c.position_um[tail])[0, 1] > 0.9
    assert np.max(np.abs(c.u_v)) > 100.0


def test_schedule_plays_in_program_order(long_runs):
    _, c, _ = long_runs[0]["rst+zpetc"]
    ops = c.op_index
    assert np.all(np.diff(ops.astype(int)) >= 0)
    assert set(np.unique(ops)) == {0, 1, 2, 3, 4}
    # nothing moves before the first index (0.7 rev: 164 ticks); the offset then reaches 4 um
    # after its 2 rev ramp, and the retract ends at -10 um with the profile cancelled
    assert np.all(c.setpoint_um[:160] == 0.0) and c.setpoint_um[200] > 0.0
    assert np.all(c.setpoint_um[700:N_TICKS // 5] == pytest.approx(4.0, abs=1e-9))
    assert c.setpoint_um[-1] == pytest.approx(-10.0, abs=1e-12)
    assert c.done[N_TICKS * 9 // 10 - 10] == 0 and c.done[-1] == 1


@pytest.mark.parametrize("controller", ["rst", "rst+zpetc"])
def test_profile_crest_at_the_programmed_phase(lathe, designs, controller):
    """The set-point reaches its maximum where the *predicted* phase is the programmed crest:
    the actual spindle angle there plus speed x lead is R + m 360/Q (within 0.05 deg)."""
    n = 40_000
    inputs, angle = _inputs(n)
    loop = _loop(designs, lathe, controller)
    c = loop.run_sil(**inputs)
    lead_s = loop.latency_lead_s
    assert lead_s == (0.0 if controller == "rst+zpetc" else 5 * DT_S)
    sp = c.setpoint_um
    # full-gain profile: ProfileOn done, ProfileOff not started (sync 3 at 60 % of the run)
    window = np.flatnonzero(c.op_index == 2)
    ks = [k for k in window[200:-200] if sp[k] >= sp[k - 1] and sp[k] > sp[k + 1]]
    assert len(ks) > 100
    errors_deg = []
    for k in ks:
        y0, y1, y2 = sp[k - 1], sp[k], sp[k + 1]
        delta = 0.5 * (y0 - y2) / (y0 - 2.0 * y1 + y2)          # parabolic vertex, ticks
        a = angle[k] + delta * (angle[k + 1] - angle[k])
        speed_rps = (angle[k + 1] - angle[k - 1]) / (2.0 * DT_S)
        predicted = a + speed_rps * lead_s
        x = (predicted - PROFILE_PHASE_DEG / 360.0) * LOBES
        errors_deg.append((x - round(x)) / LOBES * 360.0)
    errors_deg = np.abs(errors_deg)
    print(f"{controller}: crest phase error max {errors_deg.max():.4f} deg, rms {np.sqrt(np.mean(errors_deg ** 2)):.4f} deg")
    assert errors_deg.max() <= 0.05, errors_deg.max()
    # 4 um offset + 8 um crest, sampled within half a tick of it
    half_tick_rev = 0.5 * RPM / 60.0 * DT_S * 1.01
    assert 12.0 - 8.0 * (1.0 - math.cos(2 * math.pi * LOBES * half_tick_rev)) <= sp[ks].min()
    assert sp[ks].max() <= 12.0 + 1e-9


def test_chunked_runs_equal_one_run(lathe, designs):
    """State persists between calls: 5 ms chunks give the very same trace."""
    n = 6000
    inputs, _ = _inputs(n)
    one = _loop(designs, lathe, "rst+zpetc").run_sil(**inputs)
    loop = _loop(designs, lathe, "rst+zpetc")
    parts = [loop.run_sil(**{k: v[a:a + 25] for k, v in inputs.items()}) for a in range(0, n, 25)]
    for col in ("u_v", "position_um", "setpoint_um", "phase_rev", "fault", "done"):
        assert np.array_equal(np.concatenate([getattr(p, col) for p in parts]), getattr(one, col))
    assert loop.status["tick"] == n


def test_run_tick_is_the_tick_of_run_sil(lathe, designs):
    """The tick alone, fed the sensor readings of a SIL run, gives the same commands."""
    n = 8000
    inputs, _ = _inputs(n)
    sil = _loop(designs, lathe, "state-feedback").run_sil(**inputs)
    loop = configured_loop(designs, lathe, "state-feedback", cpr=CPR, latency_lead_s=5 * DT_S)
    loop.load_schedule(_schedule())
    alone = loop.run_tick(encoder_count=inputs["encoder_count"],
                          index_latch=inputs["index_latch"], index_serial=inputs["index_serial"],
                          sensor_um=sil.sensor_um, cnc_sync_index=inputs["cnc_sync_index"])
    assert alone.position_um is None
    assert np.array_equal(alone.u_v, sil.u_v)
    assert np.array_equal(alone.setpoint_um, sil.setpoint_um)


# ---- faults through the whole tick --------------------------------------------------------

def _fault_run(lathe, designs, controller="rst+zpetc", n=20_000, **extra):
    """A run with a fault injected, and the same run without it (the nominal tool path)."""
    inputs, angle = _inputs(n, encoder=extra.pop("encoder", None))
    inputs["cnc_sync_index"] = np.where(np.arange(n) < 500, 1, 2)    # offset, then the profile
    nominal = _loop(designs, lathe, controller).run_sil(**inputs)
    inputs.update(extra)
    loop = _loop(designs, lathe, controller)
    return loop, loop.run_sil(**inputs), nominal


IN_FLIGHT_TICKS = 15   # 3 ms: commands already sent (4 ticks of transport delay), stack response


def _check_safe(c, nominal, k_fault, standoff_um, code, *, settle_ticks=2000, tol_um=0.5,
                retract_tol_um=3.0):
    """Fault latched from k_fault on; the set-point never rises and ends at the stand-off.  The
    tool goes no deeper than it went without the fault while the commands in flight act, then
    only recedes, and ends within retract_tol_um of the stand-off."""
    assert np.all(c.fault[:k_fault] == 0)
    assert np.all(c.fault[k_fault:] == code)
    assert np.all(c.done[k_fault:] == 0)
    sp = c.setpoint_um[k_fault:]
    assert np.all(np.diff(sp) <= 0.0)
    assert sp[-1] == pytest.approx(standoff_um, abs=1e-12)
    assert c.safe_state[-1] == SafeState.SAFE
    window = slice(k_fault, k_fault + IN_FLIGHT_TICKS)
    deepest = np.max(c.position_um[window])
    assert deepest <= np.max(nominal.position_um[window]) + tol_um
    assert np.max(c.position_um[k_fault + IN_FLIGHT_TICKS:]) <= deepest
    assert np.all(c.position_um[k_fault + settle_ticks:] < standoff_um + retract_tol_um)


@pytest.mark.parametrize("controller", LAWS)
def test_estop_retracts_to_the_standoff(lathe, designs, controller):
    k = 12_345
    estop = np.zeros(20_000, dtype=np.uint32)
    estop[k:] = 1
    loop, c, nominal = _fault_run(lathe, designs, controller, estop=estop)
    _check_safe(c, nominal, k, lathe.stroke.min_um, Fault.ESTOP)
    assert np.max(c.u_v[k:]) <= c.u_v[k - 1]       # the command never rises past its last value
    assert loop.status["fault_name"] == "estop" and loop.status["fault_trips"] == 1


@pytest.mark.parametrize("controller", ["rst+zpetc", "pid"])
def test_sensor_failure_retracts_open_loop(lathe, designs, controller):
    """Without the sensor the command continues open loop from the last closed-loop one: no
    step, and the tool still retracts (hysteresis and force bound how close to the stand-off)."""
    k = 13_000
    bad = np.zeros(20_000, dtype=np.uint32)
    bad[k:] = 1
    _, c, nominal = _fault_run(lathe, designs, controller, sensor_fault=bad)
    # open loop, the tool's rest position is off by the hysteresis (thesis: loops of 10-15 % of
    # the stroke) and the compliance times the force (up to 25 N here)
    stroke_um = lathe.stroke.max_um - lathe.stroke.min_um
    off_um = 0.15 * stroke_um + lathe.mount.compliance_um_per_n * 25.0
    _check_safe(c, nominal, k, lathe.stroke.min_um, Fault.SENSOR_RANGE, retract_tol_um=off_um)
    assert np.max(c.u_v[k:]) <= c.u_v[k - 1]
    u_open = c.u_v[k + 1:]
    assert np.all(np.diff(u_open) <= 1e-9)                     # only ever away from the work
    assert u_open[-1] == pytest.approx(-500.0, abs=60.0)


def test_missing_index_through_the_tick(lathe, designs):
    """A dropped index pulse trips missing_index within 1.5 rev, and the tool retracts."""
    spec = EncoderSpec(lines=LINES, drop_index_revs=(40,))
    _, c, nominal = _fault_run(lathe, designs, "rst", encoder=spec)
    angle = spindle_angle_rev(RPM, DT_S, 20_000, ripple_frac=0.005, ripple_hz=5.0, start_rev=0.3)
    k = int(np.argmax(c.fault > 0))
    assert c.fault[k] == Fault.MISSING_INDEX
    assert 40.0 < angle[k] <= 41.5
    _check_safe(c, nominal, k, lathe.stroke.min_um, Fault.MISSING_INDEX)


def test_fault_paths_match_the_reference_and_clear(lathe, designs):
    """E-stop, safe state, clear, a new schedule from the stand-off: C and Python agree."""
    n1, n2 = 9000, 9000
    inputs, _ = _inputs(n1 + n2)
    inputs["cnc_sync_index"] = np.where(np.arange(n1 + n2) < 500, 1, 2)
    estop = np.zeros(n1 + n2, dtype=np.uint32)
    estop[5000:7000] = 1
    first = {k: v[:n1] for k, v in inputs.items()}
    second = {k: v[n1:] for k, v in inputs.items()}
    loop = _loop(designs, lathe, "rst+zpetc")
    refl = _reference(designs, loop, "rst+zpetc")
    plant = NonlinearPlant(lathe, seed=SEED)
    again = PhaseSchedule((Offset(target_um=2.0, ramp_revs=3.0, sync_index=2),))
    traces = []
    for part, est in ((first, estop[:n1]), (second, estop[n1:])):
        c = loop.run_sil(**part, estop=est)
        py = ref.run_loop_sil(refl, plant, part["encoder_count"], part["index_latch"],
                              part["index_serial"], part["cnc_sync_index"], part["force_n"],
                              estop=est)
        for col in ("u_v", "position_um", "setpoint_um", "current_a"):
            assert _rel(getattr(c, col), py[col]) <= 1e-9, col
        for col in ("fault", "done", "op_index", "safe_state"):
            assert np.array_equal(getattr(c, col), np.asarray(py[col])), col
        traces.append(c)
        loop.clear_faults()
        refl.clear_faults()
        loop.load_schedule(again)
        refl.load_schedule(again)
    c1, c2 = traces
    assert c1.fault[-1] == Fault.ESTOP and c1.setpoint_um[-1] == lathe.stroke.min_um
    # after the clear the new schedule starts from the stand-off and runs without a fault
    assert c2.fault.max() == 0
    assert c2.setpoint_um[0] == pytest.approx(lathe.stroke.min_um, abs=1e-9)
    assert c2.setpoint_um[-1] == pytest.approx(2.0, abs=1e-9) and c2.done[-1] == 1


def test_deadline_overrun_and_link_silence(lathe, designs):
    n = 3000
    inputs, _ = _inputs(n)
    over = np.zeros(n, dtype=np.uint32)
    over[2000] = 1
    loop = _loop(designs, lathe, "pid")
    c = loop.run_sil(**inputs, deadline_overrun=over)
    assert c.fault[1999] == 0 and np.all(c.fault[2000:] == Fault.DEADLINE_OVERRUN)
    assert loop.status["overruns"] == 1
    loop = configured_loop(designs, lathe, "pid", cpr=CPR, link_timeout_ticks=50)
    loop.load_plant(NonlinearPlant(lathe, seed=1))
    silence = np.minimum(np.arange(n), 1000)       # the host stops talking at tick 0
    c = loop.run_sil(**inputs, ticks_since_host_msg=silence)
    assert c.fault[50] == 0 and c.fault[51] == Fault.LINK_SILENCE


def test_unconfigured_and_bad_configuration_stay_safe(lathe, designs):
    loop = rt.RealTimeLoop()
    assert loop.status["fault_name"] == "config"
    block = rt.loop_config_block(
        TrackerConfig(counts_per_rev=CPR, dt_s=DT_S), SupervisorConfig.from_actuator(lathe), u_min_v=-500.0, u_max_v=500.0,
        latency_lead_s=0.001, open_loop_gain_um_per_v=0.0339)
    bad = block.copy()
    bad[rt.CONFIG_FIELDS.index("standoff_um")] = 5.0   # a stand-off into the work
    with pytest.raises(ValueError, match="configure"):
        loop.configure_blocks(bad, rt.KIND_PID, rt.pid_block_from_design(designs.pid))
    with pytest.raises(ValueError):
        ref.ReferenceLoop(bad.tolist())
    assert loop.status["fault_name"] == "config" and loop.status["configured"] == 0
    with pytest.raises(ValueError, match="configure"):
        loop.configure_blocks(block[:-1], rt.KIND_PID, rt.pid_block_from_design(designs.pid))
    inputs, _ = _inputs(200)
    c = loop.run_tick(encoder_count=inputs["encoder_count"], index_latch=inputs["index_latch"],
                      index_serial=inputs["index_serial"], sensor_um=np.full(200, 3.0))
    assert np.all(c.u_v == 0.0) and np.all(c.fault == Fault.CONFIG)
    with pytest.raises(ValueError, match="feedback law"):
        configured_loop(designs, lathe, "lqr", cpr=CPR)


def test_fault_names():
    assert rt.fault_name(int(Fault.AMPLIFIER_CURRENT)) == "amplifier_current"
    assert [rt.fault_name(c) for c in (0, 1, 4)] == ["none", "estop", "sensor_range"]


def test_the_dry_runs_tick_plays_a_profile_table_at_the_cncs_z(designs, lathe):
    """M156 (issue 15): the dry run's Z reaches the player through the tick (pt_tick_in
    cnc_z_mm): a table of 4 um at Z -10 and 12 um at Z +10 (linear between two stations) asks
    for the blend of both at Z 0, and for each station's own shape at its Z."""
    from actuator_rt.profile_series import series_from_rows
    from actuator_rt.schedule import TableOn
    series = series_from_rows([-10.0, 10.0], [(0.0, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0),
                                              (0.0, 0.0, 0.0, 0.0, 0.0, 6.0, 0.0)])
    sched = PhaseSchedule((TableOn(series=series, ramp_revs=0.2, sync_index=1),))
    n = 6000
    inputs, angle = _inputs(n, ripple_frac=0.0)
    inputs = {k: v for k, v in inputs.items() if k != "force_n"}
    inputs.update(cnc_sync_index=np.ones(n), angle_rev=angle, x_mm=np.full(n, 1e3),
                  lon_feed_mm_per_rev=np.zeros(n))
    request = {}
    for z in (-10.0, 0.0, 10.0, 30.0):
        loop = configured_loop(designs, lathe, "rst", cpr=CPR)
        loop.load_plant(NonlinearPlant(lathe, seed=1))
        loop.load_schedule(sched)
        ran, out = loop.run_dry(None, {**inputs, "z_mm": np.full(n, z)}, ("request_um",))
        assert ran == n
        request[z] = out["request_um"][n // 2:]
    np.testing.assert_allclose(request[0.0], 0.5 * (request[-10.0] + request[10.0]), atol=1e-9)
    np.testing.assert_allclose(request[10.0], 3.0 * request[-10.0], atol=1e-9)
    np.testing.assert_allclose(request[30.0], request[10.0], atol=0)     # the end station holds
    assert np.ptp(request[10.0]) == pytest.approx(12.0, abs=0.01)       # 3 lobes, 6 um crest
