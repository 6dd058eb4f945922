"""Host side of the real-time daemon: the configuration blob, finding and spawning the daemon,
the telemetry log, and plain-words errors when the daemon or its link fails."""

import os
import signal
import struct
import time
import tty

import numpy as np
import pytest

from actuator_rt import rt
from actuator_rt.actuator_config import ActuatorConfig, ControllerConfig
from actuator_rt.design import design_all
from actuator_rt.nonlinear_plant import NonlinearPlant
from actuator_rt.setup import loop_setup
from spindle_sync import rtclient as rc
from spindle_sync import runlog
from spindle_sync.config import load_config
from spindle_sync.link.transport import FdPort


def parse_blob(blob):
    magic, version, n, reserved = struct.unpack_from("<4sHHI", blob, 0)
    off, blocks = 12, []
    for _ in range(n):
        btype, kind, count = struct.unpack_from("<HHI", blob, off)
        off += 8
        blocks.append((btype, kind, np.frombuffer(blob, "<f8", count, off)))
        off += 8 * count
    assert off == len(blob)
    return magic, version, reserved, blocks


def test_config_blob_layout():
    loop = np.arange(22.0)
    blob = rc.config_blob(loop, rt.KIND_PID, [2.0, 0.5, 0.0, 0.0, 0.0], zpetc_block=[1.0, 1.0, 1.0, 0.5, 1.0],
                          plant_block=np.full(35, 0.25), plant_seed=12345)
    magic, version, reserved, blocks = parse_blob(blob)
    assert (magic, version, reserved) == (b"PTCF", 1, 0)
    assert [(b[0], b[1]) for b in blocks] == [(rc.BLOCK_LOOP, 0), (rc.BLOCK_FEEDBACK, rt.KIND_PID),
                                              (rc.BLOCK_ZPETC, 0), (rc.BLOCK_PLANT, 0)]
    np.testing.assert_array_equal(blocks[0][2], loop)
    assert blocks[3][2][-1] == 12345.0 and len(blocks[3][2]) == 36
    with pytest.raises(ValueError, match="plant_seed"):
        rc.config_blob(loop, 1, [1.0], plant_seed=1 << 53)


def test_config_blob_from_setup_is_what_the_in_process_loop_loads():
    lathe = load_config("actuators", "lathe", ActuatorConfig)
    targets = load_config("controllers", "lathe", ControllerConfig)
    designs = design_all(lathe, targets, analyse_designs=False)
    plant = NonlinearPlant(lathe, seed=3)
    setup = loop_setup(designs, lathe, targets, "rst+zpetc", encoder_counts_per_rev=16384)
    blob = rc.config_blob_from_setup(setup, plant=plant)
    _, _, _, blocks = parse_blob(blob)
    loop = rt.RealTimeLoop()
    loop.configure(setup)
    np.testing.assert_array_equal(blocks[0][2], loop.config_block)
    assert blocks[1][1] == rt.KIND_RST
    np.testing.assert_array_equal(blocks[1][2], rt.rst_block_from_design(designs.rst))
    np.testing.assert_array_equal(blocks[2][2], rt.zpetc_block_from_design(designs.zpetc))
    np.testing.assert_array_equal(blocks[3][2][:35], rt.plant_block(plant))
    assert blocks[3][2][35] == 3.0


def test_find_daemon_prefers_the_environment(tmp_path, monkeypatch):
    fake = tmp_path / "piezoturn-rtd"
    fake.write_text("#!/bin/sh\nexit 0\n")
    fake.chmod(0o755)
    monkeypatch.setenv("PIEZOTURN_RTD", str(fake))
    assert rc.find_daemon() == str(fake)
    monkeypatch.delenv("PIEZOTURN_RTD")
    found = rc.find_daemon()                 # the installed or freshly built one
    assert os.path.basename(found) == "piezoturn-rtd" and os.access(found, os.X_OK)


def test_a_silent_port_is_reported_in_plain_words():
    master, slave = os.openpty()
    tty.setraw(slave)
    try:
        with pytest.raises(rc.RtError, match="no answer .* not running"):
            rc.connect(FdPort(master), connect_timeout_s=0.3)
    finally:
        os.close(slave)


def test_a_daemon_that_dies_is_named_as_the_cause():
    dp = rc.DaemonProcess()
    client = rc.connect(dp.port, daemon=dp)
    assert client.status()["state"] == 0
    os.kill(dp.proc.pid, signal.SIGKILL)
    dp.proc.wait(timeout=5.0)
    time.sleep(0.2)
    with pytest.raises(rc.RtError, match="exited with status -9"):
        client.status()
    client.close()


def test_a_daemon_that_dies_while_a_control_command_waits_is_told_at_once():
    """The relay waits for a control answer (``sync k``) when the daemon dies: the wait ends
    with the daemon's words as soon as it is gone, not after the 3 s reply timeout (it once
    held the CNC's alarm back 2.2 s after a daemon SIGKILL)."""
    import threading
    dp = rc.DaemonProcess()
    client = rc.connect(dp.port, daemon=dp)
    assert client.status()["state"] == 0
    os.kill(dp.proc.pid, signal.SIGSTOP)          # it can no longer answer
    got = {}

    def wait_for_answer():
        t0 = time.monotonic()
        try:
            client.control("sync 1")
        except rc.RtError as exc:
            got["error"], got["after_s"] = str(exc), time.monotonic() - t0
    waiter = threading.Thread(target=wait_for_answer)
    waiter.start()
    time.sleep(0.3)
    t_kill = time.monotonic()
    os.kill(dp.proc.pid, signal.SIGKILL)
    waiter.join(timeout=10.0)
    print(f"control wait ended {time.monotonic() - t_kill:.3f} s after the kill: {got}")
    assert "exited with status -9" in got["error"] or "lost the link" in got["error"], got
    assert got["after_s"] < client.reply_timeout_s - 1.0, got      # 0.3 s of it before the kill
    client.close()


def test_a_daemon_that_cannot_start_is_reported(tmp_path):
    bad = tmp_path / "piezoturn-rtd"
    bad.write_text("#!/bin/sh\necho 'piezoturn-rtd: cannot open the port' >&2\nexit 2\n")
    bad.chmod(0o755)
    with pytest.raises(rc.RtError, match="exited with status 2 .*cannot open the port"):
        rc.DaemonProcess(executable=str(bad), ready_timeout_s=5.0)


def test_fault_words_name_the_likely_cause():
    client = rc.RtClient.__new__(rc.RtClient)
    words = client.fault_words({"fault": 5, "tick": 100, "detail": 4})
    assert "sensor" in words and "safe state" in words
    words = client.fault_words({"fault": 1, "tick": 100, "detail": 512})
    assert "512 ms of silence" in words


def test_measure_latency_reports_cyclictest_figures():
    rep = rc.measure_latency(5000.0, 0.5)
    assert rep["ticks"] + rep["missed_ticks"] == pytest.approx(2500, rel=0.05)
    assert rep["p99_us"] <= rep["p999_us"]
    line = rc.latency_line(rep)
    assert line.startswith("5000 Hz: ") and "p99_us=" in line and "max_us=" in line


def test_config_blob_options_and_repetitive_blocks():
    rep = rt.RepetitiveFeedforward(n_bins=64, gain=0.5, smooth=0.1, leak=0.0, lead_ticks=3.0,
                                   limit=5.0)
    blob = rc.config_blob(np.arange(22.0), rt.KIND_PID, [1.0, 0.0, 0.0, 0.0, 0.0],
                          repetitive_block=rep.to_block(),
                          repetitive_mode=rt.REP_LEARN_IN_PROFILE)
    _, _, _, blocks = parse_blob(blob)
    assert [b[0] for b in blocks] == [rc.BLOCK_LOOP, rc.BLOCK_FEEDBACK, rc.BLOCK_REPETITIVE,
                                      rc.BLOCK_OPTIONS]
    np.testing.assert_array_equal(blocks[2][2], rep.to_block())
    assert blocks[3][2].tolist() == [1.0]


def test_telemetry_log_events_and_arrival_times(tmp_path):
    """rtclient's TelemetryLog is the run log (spindle_sync.runlog, tests/spindle_sync/
    test_runlog.py): every record carries its arrival time, events go beside it."""
    path = tmp_path / "run.jsonl"
    log = rc.TelemetryLog(str(path), header={"program": "x"})
    t0 = time.monotonic()
    log.add({"first_seq": 0, "overflow_count": 0, "decimation": 1,
             "records": [(5, 0.1, 0.0, 0.0, 0.0, 0, 3, 0)]})
    log.event("sync", index=2, tick=7)
    log.close()
    run = runlog.read_run_log(path)
    assert t0 <= run.telemetry["host_time_s"][0] <= time.monotonic()
    assert run.events == [{"kind": "sync", "index": 2, "tick": 7}]
    log.event("late", x=1)                     # after close: ignored, not an error
    assert runlog.read_run_log(path).events == run.events


def test_daemon_on_a_given_port_and_control_answers_matched_by_command():
    """The daemon opens a line it is given (no pty of its own); answers of commands sent
    without waiting do not pass for the answer of a later command."""
    master, slave = os.openpty()
    tty.setraw(slave)
    dp = rc.DaemonProcess(port=os.ttyname(slave))
    try:
        assert dp.port is None and os.ttyname(slave) in dp.command
        for rpm in (100, 200, 300):
            dp.control_nowait(f"speed_rpm {rpm}")
        r = dp.control("sync 4")
        assert r["set"] == "sync" and r["value"] == "4" and "tick" in r
        with pytest.raises(rc.RtError, match="sync: bad index"):
            dp.control("sync x")
        st = dp.daemon_status()
        assert st["event"] == "status"
    finally:
        dp.stop()
        os.close(master)
        os.close(slave)


def test_config_blob_cut_block_is_the_surface_and_its_blank():
    """The workpiece for the sim backend (BLOCK_CUT): the surface's ``LAYOUT["cut"]`` values,
    then the blank (radius, eccentricity, its phase), whose ring the daemon computes with the
    surface's own C formula (eccentric here: a ring that is not a constant)."""
    from spindle_sync.material_config import MaterialConfig
    from spindle_sync.surface import WorkpieceSurface
    mat = load_config("materials", "12l14", MaterialConfig)
    surf = WorkpieceSurface(40.0, bins_per_rev=16, n_stations=5, station_width_mm=0.1,
                            z_start_mm=-0.5, eccentricity_um=10.0, tool_width_mm=0.4,
                            material=mat)
    setup_free = rc.config_blob(np.arange(22.0), rt.KIND_PID, [1.0, 0.0, 0.0, 0.0, 0.0],
                                cut_block=surf.download_block())
    _, _, _, blocks = parse_blob(setup_free)
    assert [b[0] for b in blocks] == [rc.BLOCK_LOOP, rc.BLOCK_FEEDBACK, rc.BLOCK_CUT]
    values = blocks[2][2]
    names = rt.LAYOUT["cut"]
    head = dict(zip(names, values[:len(names)]))
    assert (head["bins_per_rev"], head["n_stations"], head["force_on"]) == (16, 5, 1.0)
    assert head["kt_n_per_mm2"] == mat.kt_n_per_mm2 and head["tool_width_mm"] == 0.4
    radius, ecc, phase = values[len(names):]
    assert (radius, ecc, phase) == (20.0, 0.01, 0.0)
    np.testing.assert_array_equal(rt.blank_ring_mm(16, radius, ecc, phase), surf.radius_mm[0])
    assert np.ptp(surf.radius_mm[0]) == pytest.approx(0.02, abs=1e-3)   # 10 um off the axis
    # 16 values whatever the bins: a 1000-lobe part's 48,000 bins fit the 32 KiB blob too
    assert WorkpieceSurface(40.0, bins_per_rev=48000).download_block().size == len(names) + 3
