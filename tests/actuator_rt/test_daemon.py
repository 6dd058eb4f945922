"""The real-time daemon piezoturn-rtd, spawned on a pty and driven over the host link.

Covers: hello and the dictionary check, chunked uploads (idempotent, CRC echoed), configure,
arm/start to done, host silence -> safe state (never before the configured time; how soon after
it: bench/bench_host_silence.py), sensor out
of range -> retract, e-stop, host abort, a stall -> deadline_overrun, exit only in the safe
state, and the tick latency histogram (5 s).
"""

import os
import struct
import signal
import time

import numpy as np
import pytest

from actuator_rt.actuator_config import ControllerConfig
from actuator_rt.design import design_all
from actuator_rt.nonlinear_plant import NonlinearPlant
from actuator_rt.setup import loop_setup
from actuator_rt.schedule import Offset, PhaseSchedule
from spindle_sync import rtclient as rc
from spindle_sync.config import load_config
from spindle_sync.link import messages as msg
from spindle_sync.link.transport import FdPort

# The sim backend's clock is simulated: a tick that starts late on this shared machine is run
# late, never skipped, and does not fault (test_a_stall_is_counted_not_faulted_on_the_sim).
ARGS = ()
SPEED_RPM = 1280.0




@pytest.fixture(scope="module")
def cfg_blob(lathe):
    designs = design_all(lathe, load_config("controllers", "lathe", ControllerConfig),
                         analyse_designs=False)
    return rc.config_blob_from_setup(
        loop_setup(designs, lathe, load_config("controllers", "lathe", ControllerConfig), "rst",
                   encoder_counts_per_rev=16384), plant=NonlinearPlant(lathe, seed=1))


class MutePort(FdPort):
    """The host's end of the pty whose writes can be dropped: a host that falls silent."""
    muted = False
    last_write_s = 0.0       # time.monotonic() when the last bytes really went out

    def write(self, data):
        if self.muted:
            return len(data)
        n = super().write(data)
        self.last_write_s = time.monotonic()
        return n


@pytest.fixture
def daemon(tmp_path):
    made = []

    def start(*, rate_hz=5000.0, args=ARGS, telemetry=True):
        dp = rc.DaemonProcess(rate_hz=rate_hz, args=args)
        port = MutePort(dp.port.fd)
        port.name = dp.port.name
        log = rc.TelemetryLog(str(tmp_path / f"tele{len(made)}.jsonl")) if telemetry else None
        client = rc.connect(port, daemon=dp, telemetry=log)
        made.append((dp, client))
        return dp, client, port, log

    yield start
    for dp, client in made:
        client.close()
        if dp.proc.poll() is None:
            dp.stop()


def wait_for(pred, timeout_s=5.0, step_s=0.01):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(step_s)
    raise AssertionError("condition not met in time")


def run_to_offset(dp, client, cfg_blob, *, target_um=5.0, silence_ms=500, decimation=5):
    cfg = client.upload(cfg_blob, "config")
    client.configure(silence_timeout_ms=silence_ms, decimation=decimation, config=cfg)
    sched = client.upload(PhaseSchedule((Offset(target_um=target_um, ramp_revs=1.0,
                                                sync_index=1),)).to_bytes(), "schedule")
    client.arm(sched)
    dp.control(f"speed_rpm {SPEED_RPM}")
    dp.control("sync 1")
    client.start(sched[1])
    wait_for(lambda: msg.STATES[client.status()["state"]] == "done", timeout_s=5.0)
    return cfg, sched


def test_hello_reports_the_dictionary_and_limits(daemon):
    dp, client, _, _ = daemon(telemetry=False)
    r = client.hello()
    assert (r["dict_version"], r["dict_crc32"]) == (msg.DICT_VERSION, msg.dictionary_crc32())
    assert r["window"] == 8 and r["max_payload"] == 248
    assert r["max_blob_bytes"] >= 12 + 256 * 64          # a full schedule fits
    assert msg.STATES[r["state"]] == "idle" and r["fault"] == 0
    assert dp.ready["mode"] in ("realtime", "degraded")


def test_a_wrong_dictionary_locks_the_session(daemon):
    _, client, _, _ = daemon(telemetry=False)
    client.request("hello", dict_version=msg.DICT_VERSION, dict_crc32=msg.dictionary_crc32() ^ 1)
    with pytest.raises(rc.RtError, match="version_mismatch"):
        client.status()
    client.hello()                                        # the right one unlocks it again
    assert msg.STATES[client.status()["state"]] == "idle"


def test_uploads_are_idempotent_and_configure_echoes_the_crc(daemon, cfg_blob):
    _, client, _, _ = daemon(telemetry=False)
    cid, crc = client.upload(cfg_blob, "config")
    assert crc == msg.blob_crc32(cfg_blob)
    # the same blob again: already committed, the same answer, nothing re-sent
    assert client.upload(cfg_blob, "config") == (cid, crc)
    r = client.configure(silence_timeout_ms=400, decimation=0, config=(cid, crc))
    assert (r["config_crc32"], r["host_silence_timeout_ms"]) == (crc, 400)
    assert msg.STATES[client.status()["state"]] == "configured"
    with pytest.raises(rc.RtError, match="crc_mismatch"):
        client.configure(config=(cid, crc ^ 1))
    # a blob whose chunks do not add up to the announced CRC is not applied
    bad = msg.upload_messages(b"PTCF" + bytes(40), upload_id=77, blob_kind="config")
    begin = msg.decode(bad[0]).fields
    begin["blob_crc32"] ^= 0xFFFF
    assert client.request("upload_begin", **begin)["status"] == 0
    for raw in bad[1:-1]:
        client.link.send(raw)
    res = client.request("upload_commit", upload_id=77)
    assert msg.STATUSES[res["status"]] == "crc_mismatch"
    # an incomplete upload is reported with its chunk count
    part = msg.upload_messages(bytes(range(256)) * 2, upload_id=78, blob_kind="schedule",
                               chunk_bytes=100)
    client.request("upload_begin", **msg.decode(part[0]).fields)
    client.link.send(part[1])
    res = client.request("upload_commit", upload_id=78)
    assert (msg.STATUSES[res["status"]], res["chunks_received"], res["chunk_count"]) == \
        ("incomplete", 1, 6)


def test_an_earlier_schedule_can_be_armed_again(daemon, cfg_blob):
    """Schedules A, B, then A again (`piezoturn run` of programs A, B, A against one daemon):
    only the latest blob of a kind is kept, so the second A is uploaded anew (not taken for
    'already committed') and arms."""
    dp, client, _, _ = daemon(telemetry=False)
    cfg = client.upload(cfg_blob, "config")
    client.configure(config=cfg)
    a = PhaseSchedule((Offset(target_um=1.0, sync_index=1),)).to_bytes()
    b = PhaseSchedule((Offset(target_um=2.0, sync_index=1),)).to_bytes()
    ida = client.upload(a, "schedule")
    client.upload(b, "schedule")
    assert client.upload(a, "schedule") == ida
    assert msg.STATES[client.arm(ida)["state"]] == "armed"
    assert client.upload(a, "schedule") == ida            # the current one: nothing re-sent


def test_schedule_runs_to_done_and_telemetry_follows(daemon, cfg_blob):
    dp, client, _, log = daemon()
    run_to_offset(dp, client, cfg_blob, target_um=5.0)
    time.sleep(0.3)
    st = client.status()
    assert st["schedule_done_records"] == 1 and st["fault"] == 0
    tick, phase, setpoint, position, command, fault, flags = log.last_record[:7]
    assert setpoint == pytest.approx(5.0, abs=1e-6)
    assert position == pytest.approx(5.0, abs=0.3)       # the plant followed
    assert fault == 0 and flags & 0b111 == 0b111          # homed, sensor in range, done
    assert 0.0 <= phase < 1.0
    assert log.records > 0 and log.lost_on_line == 0


def test_host_silence_goes_safe_within_the_configured_time(daemon, cfg_blob):
    silence_ms = 200
    dp, client, port, log = daemon()
    run_to_offset(dp, client, cfg_blob, silence_ms=silence_ms)
    n_faults = len(client.faults)
    port.muted = True
    t_mute = port.last_write_s            # the host's silence starts with its last byte
    fault = wait_for(lambda: client.faults[n_faults:] and client.faults[n_faults], 3.0)
    measured_s = fault["host_time_s"] - t_mute
    # the safe set-point (the stand-off) arrives by telemetry while the host is still mute
    wait_for(lambda: log.last_record is not None and log.last_record[2] <= -16.89, 2.0)
    t_safe = time.monotonic() - t_mute
    port.muted = False
    print(f"host silent -> link_loss after {measured_s * 1e3:.1f} ms (daemon: "
          f"{fault['detail']} ms), stand-off reached by {t_safe * 1e3:.1f} ms")
    assert msg.FAULTS[fault["fault"]] == "link_loss"
    # the daemon trips after the timeout, not before (how soon after it depends on the load of
    # the machine: bench/bench_host_silence.py measures that, as a ratio to the timeout)
    assert fault["detail"] >= silence_ms
    assert measured_s >= silence_ms / 1e3 - 0.01
    assert "link_loss" in client.fault_words(fault)
    # back in contact: the host reads the fault and configures anew
    st = wait_for(lambda: client.status(), 3.0)
    assert msg.STATES[st["state"]] == "safe" and msg.FAULTS[st["fault"]] == "link_loss"
    client.configure(silence_timeout_ms=silence_ms)
    assert msg.STATES[client.status()["state"]] == "configured"


def test_sensor_out_of_range_retracts(daemon, cfg_blob, lathe):
    dp, client, _, log = daemon()
    run_to_offset(dp, client, cfg_blob, decimation=1)
    recs = []
    log_add = log.add

    def keep(fields):
        recs.extend(fields["records"])
        log_add(fields)
    log.add = keep
    dp.control("sensor_fault 1")
    fault = wait_for(lambda: client.faults and client.faults[-1], 2.0)
    assert msg.FAULTS[fault["fault"]] == "sensor_range"
    wait_for(lambda: recs and recs[-1][2] <= lathe.stroke.min_um + 0.01, 2.0)
    sp = [r[2] for r in recs if r[0] >= fault["tick"]]
    assert all(b <= a + 1e-6 for a, b in zip(sp, sp[1:]))    # never toward the work
    assert sp[-1] == pytest.approx(lathe.stroke.min_um, abs=1e-4)
    assert all(not r[6] & 2 for r in recs if r[0] >= fault["tick"])   # flagged out of range
    st = client.status()
    assert msg.STATES[st["state"]] == "safe"


def test_estop_retracts_and_a_configure_clears_it(daemon, cfg_blob, lathe):
    dp, client, _, log = daemon()
    run_to_offset(dp, client, cfg_blob)
    dp.control("estop 1")
    fault = wait_for(lambda: client.faults and client.faults[-1], 2.0)
    assert msg.FAULTS[fault["fault"]] == "estop"
    wait_for(lambda: log.last_record[2] <= lathe.stroke.min_um + 0.01, 2.0)
    # still pressed: a configure clears the latch, and it trips again at once
    client.configure()
    wait_for(lambda: len(client.faults) == 2, 2.0)
    dp.control("estop 0")
    client.configure()
    time.sleep(0.3)
    st = client.status()
    assert (msg.STATES[st["state"]], st["fault"], len(client.faults)) == ("configured", 0, 2)


def test_abort_goes_safe(daemon, cfg_blob):
    dp, client, _, _ = daemon()
    run_to_offset(dp, client, cfg_blob)
    r = client.abort("operator")
    assert msg.FAULTS[r["fault"]] == "host_abort"
    fault = wait_for(lambda: client.faults and client.faults[-1], 2.0)
    assert msg.FAULTS[fault["fault"]] == "host_abort"
    assert msg.STATES[client.status()["state"]] == "safe"


def _stall(dp, seconds):
    os.kill(dp.proc.pid, signal.SIGSTOP)          # the whole daemon stalls
    time.sleep(seconds)
    os.kill(dp.proc.pid, signal.SIGCONT)


def test_a_stall_is_counted_not_faulted_on_the_sim(daemon, cfg_blob, lathe):
    """The sim backend's world only moves when the loop ticks: a 100 ms stall of the whole
    daemon is caught up (every missed tick run, back to back), counted in the latency report
    and the status, and faults nothing; the schedule after it still plays."""
    dp, client, _, log = daemon()
    run_to_offset(dp, client, cfg_blob, silence_ms=2000)
    before = dp.latency()
    assert before["clock"] == "simulated" and before["stall_fault"] is False
    _stall(dp, 0.1)
    time.sleep(0.2)
    lat = dp.latency()
    # >= 500 deadlines passed while stopped (a longer stop on a loaded machine: more)
    assert lat["caught_up_ticks"] - before["caught_up_ticks"] >= 450
    assert lat["stalls"] > before["stalls"] and lat["max_us"] >= 90e3
    assert lat["missed_ticks"] == before["missed_ticks"]          # none skipped
    st = client.status()
    assert (msg.STATES[st["state"]], st["fault"], client.faults) == ("done", 0, [])
    timing = client.control("timing")                   # the same counters over the link
    assert timing["stalls"] >= lat["stalls"] and timing["clock"] == "simulated"
    # the loop still runs its schedule: a new offset is played to its end after the stall
    sched = client.upload(PhaseSchedule((Offset(target_um=-2.0, ramp_revs=1.0,
                                                sync_index=1),)).to_bytes(), "schedule")
    client.arm(sched)
    client.start(sched[1])
    wait_for(lambda: msg.STATES[client.status()["state"]] == "done", timeout_s=5.0)
    assert log.last_record[2] == pytest.approx(-2.0, abs=1e-6)


def test_stall_latches_deadline_overrun_when_asked(daemon, cfg_blob):
    """--stall-fault-us given: the hardware rule on the sim backend (a tick that starts more
    than 20 ms late latches deadline_overrun), to practise the fault path."""
    dp, client, _, _ = daemon(args=("--stall-fault-us", "20000"))
    run_to_offset(dp, client, cfg_blob, silence_ms=2000)
    _stall(dp, 0.1)
    fault = wait_for(lambda: client.faults and client.faults[-1], 2.0)
    assert msg.FAULTS[fault["fault"]] == "deadline_overrun"
    lat = dp.latency()
    assert lat["max_us"] >= 90e3 and lat["caught_up_ticks"] >= 450   # 100 ms at 5 kHz
    assert lat["stall_fault"] is True


def test_exit_leaves_the_tool_retracted(daemon, cfg_blob, lathe):
    dp, client, _, _ = daemon()
    run_to_offset(dp, client, cfg_blob, target_um=5.0)
    report = dp.stop()
    final = report["final"]
    assert dp.proc.returncode == 0
    assert final["safe_state"] == 3                         # SAFE: retracted and holding
    assert final["setpoint_um"] == pytest.approx(lathe.stroke.min_um, abs=1e-4)


def test_parent_gone_exits_in_the_safe_state(daemon, cfg_blob):
    dp, client, _, _ = daemon()
    run_to_offset(dp, client, cfg_blob)
    dp.proc.stdin.close()                                   # as when the host process dies
    assert dp.proc.wait(timeout=10.0) == 0
    time.sleep(0.1)
    assert dp.exit_report["final"]["safe_state"] == 3


@pytest.mark.parametrize("rate_hz", [5000.0, 20000.0])
def test_latency_histogram_5s(rate_hz):
    duration_s = 2.5                     # 5 s in all over the two rates
    dp = rc.DaemonProcess(rate_hz=rate_hz, args=("--port", "none", "--control", "none",
                                                  "--duration-s", str(duration_s)))
    # the daemon was given its own --port none; the pty made for it stays unused
    assert dp.proc.wait(timeout=duration_s + 15.0) == 0
    time.sleep(0.1)
    rep = dp.exit_report
    dp.port.close()
    print(f"{rate_hz:g} Hz, {duration_s} s, {rep['mode']}: overruns={rep['overruns']} "
          f"p99_us={rep['p99_us']} max_us={rep['max_us']:.1f}")
    hist = dict((us, n) for us, n in rep["histogram_us"])
    assert sum(hist.values()) == rep["ticks"]                       # one per wake-up
    # every period ran (on time, or caught up after a late wake-up) or was counted as missed:
    # the rate holds to 2 %
    expected = rate_hz * duration_s
    assert rep["ticks"] + rep["caught_up_ticks"] + rep["missed_ticks"] == \
        pytest.approx(expected, rel=0.02)
    assert rep["clock"] == "simulated" and rep["missed_ticks"] == 0
    assert rep["p50_us"] <= rep["p99_us"] <= rep["p999_us"]
    assert rep["min_us"] <= rep["mean_us"] <= rep["max_us"] + 1e-9
    assert rep["p99_us"] <= max(rep["max_us"], 1000.0) + 1.0
    assert rep["overruns"] <= rep["ticks"]
    assert rep["mode"] == ("realtime" if rep["sched_fifo"] and rep["mlock"] else "degraded")


def test_clear_after_a_sensor_fault_holds_without_a_new_fault(daemon, cfg_blob, lathe):
    """The loop ran open loop while the sensor was out; the clear restarts the controller at
    the present command (bumpless), so no amplifier_current trip follows it."""
    dp, client, _, log = daemon()
    run_to_offset(dp, client, cfg_blob)
    dp.control("sensor_fault 1")
    fault = wait_for(lambda: client.faults and client.faults[-1], 2.0)
    assert msg.FAULTS[fault["fault"]] == "sensor_range"
    wait_for(lambda: log.last_record[2] <= lathe.stroke.min_um + 0.01, 2.0)
    time.sleep(0.1)
    dp.control("sensor_fault 0")
    client.configure()
    time.sleep(0.5)
    st = client.status()
    assert (msg.STATES[st["state"]], st["fault"], len(client.faults)) == ("configured", 0, 1)
    tick, _, setpoint, position, command, fault_code, flags = log.last_record[:7]
    assert setpoint == pytest.approx(lathe.stroke.min_um, abs=1e-4) and fault_code == 0
    # closed loop again, held retracted (the plant's creep leaves the last ~2 um of the
    # stand-off beyond the amplifier's reach: the command rests at its limit)
    assert flags & 2 and position <= lathe.stroke.min_um + 3.0
    assert command == pytest.approx(-500.0, abs=1.0)


def test_control_answers_carry_the_loop_tick(daemon):
    dp, _, _, _ = daemon(telemetry=False)
    a = dp.control("sync 3")
    time.sleep(0.05)
    b = dp.control("speed_rpm 100")
    assert a["set"] == "sync" and 0 <= a["tick"] < b["tick"]
    assert b["tick"] - a["tick"] >= 0.05 * 5000 * 0.9        # the loop ticked meanwhile


def test_the_control_channel_over_the_link(daemon):
    """What `piezoturn run --rt PORT` needs of a daemon it did not start: the CNC's sync index
    and spindle speed for the backend, over the link (message `control`), answered with the
    loop's tick as on the daemon's own channel."""
    dp, client, _, _ = daemon(telemetry=False)
    a = client.control("sync 4")
    b = client.control("speed_rpm 321.5")
    assert (a["set"], a["value"], b["set"]) == ("sync", "4", "speed_rpm")
    assert 0 <= a["tick"] <= b["tick"]
    dp.control_nowait("sim_state")
    state = dp.wait_event("sim_state", 2.0)
    assert (state["sync_index"], state["speed_rpm"]) == (4, 321.5)
    with pytest.raises(rc.RtError, match="unknown sim input"):
        client.control("warp_drive 1")
    client.control_nowait("sync x")                     # refused: kept, not lost
    wait_for(lambda: client.control_errors, 2.0)
    assert "bad index" in client.control_errors[0]
    # only a line of printable ASCII is a command; the sync index stays
    client.link.send(msg.encode("control", ref=9, text=b"sync\x001"))
    wait_for(lambda: len(client.control_errors) == 2, 2.0)
    assert "printable ASCII" in client.control_errors[1]
    dp.control_nowait("sim_state")
    assert dp.wait_event("sim_state", 2.0)["sync_index"] == 4


# ---- the fault state machine under random command sequences (issue 12, item 4) -------------

class _Keep(rc.TelemetryLog):
    """The telemetry log, keeping every record in memory too."""

    def __post_init__(self):
        super().__post_init__()
        self.kept = []

    def add(self, fields):
        self.kept.extend(tuple(r) for r in fields["records"])
        super().add(fields)


def _tick(client):
    return client.control("timing")["tick"]


@pytest.fixture(scope="module")
def shipped_blob():
    """The bundled lathe as shipped (hysteresis off): its amplifier reaches the stand-off, where
    the reading rests a few nm beyond the stroke (what the double clear of issue 12 tripped
    on)."""
    from actuator_rt.actuator_config import ActuatorConfig
    act = load_config("actuators", "lathe", ActuatorConfig)
    targets = load_config("controllers", "lathe", ControllerConfig)
    designs = design_all(act, targets, analyse_designs=False)
    return rc.config_blob_from_setup(loop_setup(designs, act, targets, "rst",
                                                encoder_counts_per_rev=16384),
                                     plant=NonlinearPlant(act, seed=1))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_random_commands_keep_the_fault_state_machine(tmp_path, shipped_blob, seed):
    """Random sequences of configure / arm / start / abort / clear and injected faults (e-stop,
    sensor, lost index, host silence) against the daemon, checked against docs/faults.md:

    * never toward the work: while a fault is latched, the set-point never rises;
    * latched until cleared: a fault only goes away within a clear (or a reconfiguration);
    * clearable when the cause is gone: a clear with every cause removed leaves the loop
      configured and fault-free; with a cause left it trips again;
    * arm and start only where the state machine allows them (else refused, bad_state).
    """
    import random
    rng = random.Random(seed)
    dp = rc.DaemonProcess(rate_hz=5000.0)
    port = MutePort(dp.port.fd)
    port.name = dp.port.name
    log = _Keep(str(tmp_path / f"fsm{seed}.jsonl"), header={"program": "x"})
    client = rc.connect(port, daemon=dp, telemetry=log)
    cause = {"estop": 0, "sensor_fault": 0, "drop_index": 0}
    clears = []                                   # (tick before, tick after) of each clear
    try:
        cfg = client.upload(shipped_blob, "config")
        client.configure(silence_timeout_ms=200, decimation=1, config=cfg)
        client.control("speed_rpm 1280")
        client.control("sync 1")
        sched = [PhaseSchedule((Offset(target_um=t, ramp_revs=1.0, sync_index=1),)).to_bytes()
                 for t in (2.0, 5.0, -3.0)]
        for step in range(22):
            action = rng.choice(["abort", "clear", "reconfigure", "arm_start", "arm_start",
                                 "estop", "sensor_fault", "drop_index", "mute", "wait"])
            state = msg.STATES[client.status()["state"]]
            if action in ("clear", "reconfigure"):
                if rng.random() < 0.7:             # mostly with every cause removed
                    for k in cause:
                        if cause[k]:
                            client.control(f"{k} 0")
                            cause[k] = 0
                t0 = _tick(client)
                client.configure(silence_timeout_ms=200, decimation=1,
                                 config=cfg if action == "reconfigure" else None)
                time.sleep(0.25)                  # a lost index trips again after 1.25 rev
                clears.append((t0, _tick(client)))
                st = client.status()
                if any(cause.values()):
                    assert msg.STATES[st["state"]] == "safe", (step, action, cause, st)
                elif state in ("safe", "configured", "done"):
                    assert (msg.STATES[st["state"]], st["fault"]) == ("configured", 0), \
                        (step, action, st)
            elif action == "arm_start":
                s = client.upload(rng.choice(sched), "schedule")   # only the latest is kept
                if state in ("configured", "done", "armed"):
                    client.arm(s)
                    client.start(s[1])
                    time.sleep(0.15)
                else:
                    with pytest.raises(rc.RtError, match="bad_state"):
                        client.arm(s)
            elif action == "abort":
                r = client.abort("operator")
                assert msg.STATES[r["state"]] in ("safe", "idle") or r["fault"], r
                time.sleep(0.1)
                assert msg.STATES[client.status()["state"]] == "safe"
            elif action in cause:
                cause[action] ^= 1
                client.control(f"{action} {cause[action]}")
                time.sleep(0.15)
                if cause[action] and action != "drop_index" and state != "idle":
                    assert msg.STATES[client.status()["state"]] == "safe", (step, action)
            elif action == "mute":
                port.muted = True
                time.sleep(0.35)                  # past the 200 ms host-silence timeout
                port.muted = False
                time.sleep(0.05)
                assert msg.FAULTS[client.status()["fault"]] != "none"
            else:
                time.sleep(0.1)
        time.sleep(0.1)
    finally:
        client.close()
        dp.stop()
    recs = sorted({r[0]: r for r in log.kept}.values())
    assert len(recs) > 5000

    def in_a_clear(tick):
        return any(t0 <= tick <= t1 + 2 for t0, t1 in clears)

    for a, b in zip(recs, recs[1:]):
        if b[0] != a[0] + 1:
            continue                                   # a record lost on the line
        if a[5] and b[5]:
            # faulted: the set-point never toward the work (a clear that trips again at once
            # holds where it was, so this holds across it too)
            assert b[2] <= a[2] + 1e-6, (a, b)
        if a[5] and b[5] != a[5]:
            # latched: the fault goes away (or becomes another) only within a clear
            assert in_a_clear(b[0]), \
                f"fault {msg.FAULTS[a[5]]} became {msg.FAULTS[b[5]]} at tick {b[0]} uncleared"


# ---- the sim backend's workpiece (issue 12, item 6) ----------------------------------------

def _workpiece_blob(lathe, surface):
    designs = design_all(lathe, load_config("controllers", "lathe", ControllerConfig),
                         analyse_designs=False)
    return rc.config_blob_from_setup(
        loop_setup(designs, lathe, load_config("controllers", "lathe", ControllerConfig), "rst",
                   encoder_counts_per_rev=16384), plant=NonlinearPlant(lathe, seed=1),
        surface=surface)


def test_the_sim_backend_cuts_its_workpiece_with_the_dry_runs_force(daemon, lathe):
    """A blank in the configuration (cut block) and the CNC's tool over the control channel:
    the tool held 5 um into a 40 mm blank cuts it for one revolution with the force of
    csrc/cut.c (Eq 4.69: 13 N for the 5 um chip under a 0.4 mm tool in 12L14, the peak of
    the same routine in process within a factor 2: the actuator gives way under it),
    then -- nothing left to cut at that radius -- the force is gone; away, no force."""
    from spindle_sync.material_config import MaterialConfig
    from spindle_sync.surface import WorkpieceSurface
    mat = load_config("materials", "12l14", MaterialConfig)
    surf = WorkpieceSurface(40.0, bins_per_rev=720, n_stations=8, station_width_mm=0.1,
                            z_start_mm=-0.8, tool_width_mm=0.4, material=mat)
    dp, client, _, _ = daemon(telemetry=False)
    cfg = client.upload(_workpiece_blob(lathe, surf), "config")
    client.configure(silence_timeout_ms=2000, decimation=0, config=cfg)
    dp.control("speed_rpm 600")                       # 10 rev/s: a revolution is 100 ms
    dp.control("tool away")
    time.sleep(0.05)
    dp.control_nowait("sim_state")
    state = dp.wait_event("sim_state", 2.0)
    assert state["workpiece"] == 1 and state["tool_known"] == 0 and state["cut_force_n"] == 0.0
    # far outside the blank, then 5 um into it, arriving over 5 ms as a CNC report would
    dp.control("tool 30.0 -0.4 0 0")
    dp.control("tool 19.995 -0.4 0.005 0")
    forces = []
    end = time.monotonic() + 0.3
    while time.monotonic() < end:
        dp.control_nowait("sim_state")
        forces.append(dp.wait_event("sim_state", 2.0)["cut_force_n"])
        time.sleep(0.005)
    # the force of that chip from the same routine in process (no actuator deflection there;
    # the daemon's actuator gives way a little under the force: a smaller chip)
    ref = WorkpieceSurface(40.0, bins_per_rev=720, n_stations=8, station_width_mm=0.1,
                           z_start_mm=-0.8, tool_width_mm=0.4, material=mat)
    a = np.arange(1, 2001) * (10.0 / 5000.0)
    full = ref.cut_state.run(a, np.full(a.size, 19.995), np.full(a.size, -0.4))["feed_n"]
    print(f"cut force: daemon peak {max(forces):.1f} N, in process {np.max(full[:400]):.1f} N")
    assert max(forces) > 0.5 * np.max(full[:400])
    assert forces[-1] == pytest.approx(0.0, abs=0.05 * max(forces))   # cut away after a rev
    dp.control("tool away")
    dp.control_nowait("sim_state")
    assert dp.wait_event("sim_state", 2.0)["tool_known"] == 0


def test_a_workpiece_block_that_does_not_fit_is_refused(daemon, lathe):
    """A cut block that is not a blank (here an eccentricity larger than the radius) is refused
    at upload (the daemon checks the blob when it is committed); bad `tool` commands are
    refused with their reason."""
    from spindle_sync.surface import WorkpieceSurface
    surf = WorkpieceSurface(40.0, bins_per_rev=64, n_stations=2)
    blob = bytearray(_workpiece_blob(lathe, surf))
    assert struct.unpack("<d", blob[-16:-8])[0] == 0.0          # the eccentricity, last but one
    blob[-16:-8] = struct.pack("<d", 25.0)
    dp, client, _, _ = daemon(telemetry=False)
    with pytest.raises(rc.RtError, match="did not apply the config upload: bad_value"):
        client.upload(bytes(blob), "config")
    for bad, words in (("tool 1 2", "expected X_MM Z_MM SPAN_S"), ("tool 1 2 -1 0", "span"),
                       ("tool 1 2 0 nan", "bad number")):
        with pytest.raises(rc.RtError, match=words):
            dp.control(bad)
