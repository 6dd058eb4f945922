"""Live runs end to end over ptys: the daemon (sim backend), the mock CNC in its own process,
the relay between them, the telemetry log and the result rebuilt from it; and the faults of
issue 6, acceptance 3: a missing index aborts the profile (the tool retracts, the CNC alarms),
a CNC handshake timeout alarms the CNC and retracts the actuator; and those of issue 12: a
killed daemon and a pulled link alarm the CNC within 100 ms (the host's kill:
tests/spindle_sync/test_command_run.py)."""

import os
import signal
import time

import numpy as np
import pytest
from _failsafe import (StarvationProbe, assert_alarmed_in_time, assert_logged_up_to,
                       wait_daemon_safe)

from spindle_sync.prepare import prepare
from spindle_sync.link import messages as msg
from spindle_sync.livejob import LiveLog, LiveOptions, read_log, result_from_log, run_live
from spindle_sync.metrics import compute_metrics

# The dwell puts the first sync point mid-revolution.  Without it, it falls within a few ticks
# after an index pulse, and then the report's "what the program asks for" (the unled schedule
# on the true phase) may start the profile one revolution earlier than the daemon's player
# (which decides on the phase predicted its ZPETC preview ahead): a known gap between the two
# evaluations (issue 12 report), not what these tests are about.
PROFILE = """G21 G18 G7 G90 G94
G97 S600 M3
G0 X52 Z1
G4 P0.04
M150 P-10
G0 X50 Z0.5
G95 F0.05
M150 P0 Q2
M154 P10 Q2 R0 K1
G1 Z-0.5
M155 K1
M150 P-10
M159 Q10
G0 X60
M5
M2
"""

TIMEOUT = """G21 G18 G7 G90 G94
G97 S600 M3
G0 X52 Z1
M150 P-5 Q60
M159 Q0.3
G0 X60
M5
M2
"""

# The sim backend never faults on a late tick.  This shared machine may also keep the host from
# running for seconds (seen: 4 s with the suite niced beside other sessions); these tests are
# about what the relay and the log do, so the host-silence rules get room (their defaults are
# the subject of test_command_run.py's runs and of the fail-safe tests below).
OPTIONS = LiveOptions(silence_timeout_ms=10000, cnc_host_timeout_s=10.0)
HEADER = {"machine": "linuxcnc-sim-lathe", "actuator": "lathe", "controller": "lathe"}
STANDOFF_UM = -16.9


def _live(tmp_path, text, name, **kw):
    prep = prepare(text, filename=f"{name}.ngc")
    assert prep.ok, [d.format() for d in prep.diagnostics.items]
    log = str(tmp_path / f"{name}.run.jsonl")
    res = run_live(prep, text, log, OPTIONS, header=HEADER, show_progress=False, **kw)
    return prep, res, log


def test_done_index_follows_only_records_after_the_sync(tmp_path):
    log = LiveLog(str(tmp_path / "unit.jsonl"), {})
    from actuator_rt.rt import TELEMETRY_DONE, TELEMETRY_HOMED, TELEMETRY_SENSOR_IN_RANGE
    from spindle_sync.link.messages import TelemetryRecord
    ok = TELEMETRY_HOMED | TELEMETRY_SENSOR_IN_RANGE
    rec = lambda tick, done: TelemetryRecord(  # noqa: E731
        tick, 0.0, 0.0, 0.0, 0.0, 0, ok | (TELEMETRY_DONE if done else 0))
    log.add({"first_seq": 0, "overflow_count": 0, "decimation": 1,
             "records": [rec(10, True)]})
    assert log.done_index == 0
    log.sync_given(1, tick=20)
    log.add({"first_seq": 1, "overflow_count": 0, "decimation": 1,
             "records": [rec(15, True)]})          # before the daemon saw sync 1: no answer
    assert log.done_index == 0
    log.add({"first_seq": 2, "overflow_count": 0, "decimation": 1,
             "records": [rec(20, False), rec(21, True)]})
    assert log.done_index == 1
    log.sync_given(2, tick=40)
    assert log.done_index == 1
    log.add({"first_seq": 4, "overflow_count": 0, "decimation": 1, "records": [rec(41, False)]})
    assert log.done_index == 1
    log.close()


def test_a_live_profile_runs_to_the_end_and_its_log_rebuilds_the_run(tmp_path):
    prep, res, log = _live(tmp_path, PROFILE, "profile")
    assert res.ok, (res.alarm, res.fault, res.problems)
    assert res.final["safe_state"] == 3               # the daemon left the tool retracted
    data = read_log(log)
    assert data.header["program"] == PROFILE
    assert [s["index"] for s in data.syncs] == sorted(s["index"] for s in data.syncs)
    assert data.event("stop")["finished"] and data.ticks.size > 10_000
    r = result_from_log(log, prepared=prep)
    doc, _ = compute_metrics(r)
    assert r.finished and doc["ok"]
    prof = [op for op in doc["ops"] if op["kind"] == "profile"][0]
    assert prof["freq_hz"] == pytest.approx(20.0, abs=1e-6)       # 2 lobes at 600 rpm
    assert prof["tracking_rms_um"] < 1.0 and abs(prof["phase_error_deg"]) < 2.0
    # the part got the 10 um p-p ellipse where the profile cut it at full gain
    st = [s for s in doc["surface"]["stations"] if s.get("profile_line") == 9]
    assert st and all(s["profile_pp_um"] == pytest.approx(10.0, abs=1.0) for s in st)


def test_missing_index_aborts_the_profile_and_retracts(tmp_path):
    prep = prepare(PROFILE, filename="p.ngc")
    profile_sync = [op.sync_index for op in prep.schedule.ops if op.kind == "profile"][0]

    def drop_index(ev, dp, client):
        if ev.kind == "S" and ev.fields["index"] == profile_sync:
            dp.control("drop_index 1")

    _, res, log = _live(tmp_path, PROFILE, "noindex", on_cnc_event=drop_index)
    assert not res.ok and "missing_index" in res.fault
    assert res.alarm.startswith("E_HOST_ABORT")           # the CNC was stopped
    assert res.final["safe_state"] == 3
    data = read_log(log)
    fault = data.event("fault")
    assert fault["name"] == "missing_index"
    after = data.records[data.ticks >= fault["tick"]]
    assert np.all(np.diff(after[:, 2]) <= 1e-6)           # the set-point never toward the work
    assert after[-1, 2] == pytest.approx(STANDOFF_UM, abs=1e-3)
    assert np.all(after[:, 5] == 6)                        # telemetry: fault missing_index


def test_a_handshake_timeout_alarms_the_cnc_and_retracts_the_actuator(tmp_path):
    _, res, log = _live(tmp_path, TIMEOUT, "timeout")
    assert not res.ok and res.alarm.startswith("E_ABORT") and "not done" in res.alarm
    assert "host_abort" in res.fault
    assert res.final["safe_state"] == 3
    data = read_log(log)
    last = data.records[-1]
    assert last[2] == pytest.approx(STANDOFF_UM, abs=1e-3)
    assert msg.FAULTS[int(last[5])] == "host_abort"


# ---- fail-safe: the CNC always hears about it (issue 12, item 2) ---------------------------

def _profile_sync():
    prep = prepare(PROFILE, filename="p.ngc")
    return prep, [op.sync_index for op in prep.schedule.ops if op.kind == "profile"][0]


def _alarm_after(log, t_event):
    data = read_log(log)
    alarm = data.event("alarm")
    assert alarm is not None, [e["kind"] for e in data.events]
    return data, alarm, alarm["wall_s"] - t_event


def test_a_killed_daemon_alarms_the_cnc_within_100_ms(tmp_path):
    """SIGKILL of the daemon while the profile cuts: the host sees the process gone and sends
    the machine's abort sequence; the CNC feed-holds and alarms (E_HOST_ABORT) within 100 ms;
    the log reads up to the kill.  (The retract is then the amplifier's own watchdog's job: a
    killed daemon can do nothing, docs/daemon.md.)"""
    prep, profile_sync = _profile_sync()
    when = {}

    def kill_daemon(ev, dp, client):
        if ev.kind == "S" and ev.fields["index"] == profile_sync and not when:
            time.sleep(0.2)                              # in the cut
            when["t"] = time.monotonic()
            os.kill(dp.proc.pid, signal.SIGKILL)

    with StarvationProbe() as probe:
        _, res, log = _live(tmp_path, PROFILE, "killed", on_cnc_event=kill_daemon)
        data, alarm, latency = _alarm_after(log, when["t"])
        assert_alarmed_in_time(latency, probe, when["t"], "daemon SIGKILL")
    assert not res.ok and alarm["code"] == "E_HOST_ABORT"
    assert any("exited with status -9" in p for p in res.problems), res.problems
    assert "exited with status -9" in data.event("cnc_abort")["reason"]
    # telemetry up to the kill: the last record arrived no earlier than 50 ms before it
    assert_logged_up_to(float(data.host_time_s[-1]), probe, when["t"], "daemon SIGKILL")
    assert data.event("stop") is not None


def test_a_pulled_link_alarms_the_cnc_and_the_daemon_retracts(tmp_path):
    """The line to a daemon at a port (`--rt PORT`, here the far end of a fault proxy) is cut
    while the profile cuts: the host's port closes, the CNC is alarmed within 100 ms; the
    daemon, alone, goes safe when the host has been silent for its timeout and retracts to the
    stand-off; the log reads up to the cut."""
    from spindle_sync import rtclient as rc
    from spindle_sync.link.faultproxy import FaultProxy, Faults
    prep, profile_sync = _profile_sync()
    proxy = FaultProxy.ptys(Faults(), Faults(), seed=5)
    dp = rc.DaemonProcess(port=proxy.url_b)
    when = {}

    def pull(ev, _dp, client):
        if ev.kind == "S" and ev.fields["index"] == profile_sync and not when:
            time.sleep(0.2)
            when["t"] = time.monotonic()
            proxy.disconnect()

    try:
        with StarvationProbe() as probe:
            log = str(tmp_path / "pulled.run.jsonl")
            # the daemon's host-silence 3 s (at a port: 500 ms by default), so that a host
            # starved by this loaded machine before the cut does not end the run first
            res = run_live(prep, PROFILE, log,
                           LiveOptions(rt=proxy.url_a, silence_timeout_ms=3000,
                                       cnc_host_timeout_s=10.0), header=HEADER,
                           show_progress=False, on_cnc_event=pull)
            data, alarm, latency = _alarm_after(log, when["t"])
            assert_alarmed_in_time(latency, probe, when["t"], "pulled link")
        assert not res.ok and alarm["code"] == "E_HOST_ABORT"
        assert any("port_closed" in p or "closed or failed" in p for p in res.problems), \
            res.problems
        # the daemon on its own: link_silence, hold, retract to the stand-off
        st = wait_daemon_safe(dp, 15.0)
        assert st["fault"] == "link_silence" and st["safe_state"] == 3, st
        assert st["setpoint_um"] == pytest.approx(STANDOFF_UM, abs=1e-3)
        assert_logged_up_to(float(data.host_time_s[-1]), probe, when["t"], "pulled link")
    finally:
        dp.stop()
        proxy.close()
