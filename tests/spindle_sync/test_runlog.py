"""The run log (spindle_sync.runlog): 32-byte binary telemetry records with a header naming
their fields, beside a small JSON-lines file of events; both readable while they are written
and after the writer was killed, up to the last whole record."""

import json
import os
import signal
import struct
import subprocess
import sys
import time

import numpy as np
import pytest

from spindle_sync import runlog

REC = (1, 0.5, 1.0, 0.9, 10.0, 0, 7, 3)     # tick, phase, sp, pos, cmd, fault, flags, op


def _msg(first, n, tick0=0):
    return {"first_seq": first, "overflow_count": 0, "decimation": 1,
            "records": [(tick0 + i, 0.25, 1.0 + i, 0.9, 10.0, 0, 7, 2) for i in range(n)]}


def test_records_are_32_bytes_and_the_header_names_the_fields(tmp_path):
    path = tmp_path / "run.jsonl"
    log = runlog.TelemetryLog(str(path), header={"program": "M2\n"})
    log.add(_msg(0, 9))
    log.add_cnc({"t_s": 1.5, "wall_s": time.monotonic(), "x_mm": 50.0, "z_mm": -2.5,
                 "rpm": 1280.0, "command_rpm": 1280.0, "state": 1, "line": 14, "sync": 3})
    log.close()
    tlm = path.with_suffix(".tlm")
    start = runlog.telemetry_header_bytes(tlm)
    assert (tlm.stat().st_size - start) == 10 * runlog.RECORD_BYTES == 320
    head = json.loads(tlm.read_bytes()[len(runlog.MAGIC) + 4:start])
    names = [f[0] for f in head["kinds"]["telemetry"]["fields"]]
    assert {"tick", "phase_rev", "setpoint_um", "position_um", "command_v", "fault", "flags",
            "op_index", "host_us"} <= set(names)
    assert head["record_bytes"] == 32 and head["events"] == "run.jsonl"
    run = runlog.read_run_log(path)
    assert run.header["telemetry"] == "run.tlm" and run.header["program"] == "M2\n"
    np.testing.assert_array_equal(run.telemetry["tick"], np.arange(9))
    np.testing.assert_allclose(run.telemetry["setpoint_um"], 1.0 + np.arange(9))
    assert set(run.telemetry["op_index"]) == {2} and set(run.telemetry["flags"]) == {7}
    assert run.cnc["line"][0] == 14 and run.cnc["sync"][0] == 3
    assert run.cnc["x_mm"][0] == pytest.approx(50.0) and run.cnc["z_mm"][0] == -2.5
    assert abs(run.cnc["wall_s"][0] - time.monotonic()) < 60.0        # the host's clock


def test_gaps_and_overflow_are_counted(tmp_path):
    log = runlog.TelemetryLog(str(tmp_path / "g.jsonl"))
    log.add(_msg(0, 9))
    log.add({**_msg(12, 3, tick0=12), "overflow_count": 2})
    log.add({**_msg(9, 3, tick0=9), "overflow_count": 2})   # a late datagram: not a gap
    assert (log.records, log.lost_on_line, log.overflow) == (15, 3, 2)
    assert log.last_record[0] == 11
    log.close()


def test_a_log_reads_while_written_and_after_a_cut(tmp_path):
    path = tmp_path / "c.jsonl"
    log = runlog.TelemetryLog(str(path), header={"program": "x"})
    log.add(_msg(0, 9))
    log.event("sync", index=1, tick=3)
    run = runlog.read_run_log(path)                # nothing closed yet
    assert run.telemetry.size == 9 and run.events[0]["kind"] == "sync"
    log.add(_msg(9, 9, tick0=9))
    log.event("alarm", code="E_X")
    log.close()
    tlm = path.with_suffix(".tlm")
    # a writer killed in the middle of a record and of an event line
    with open(tlm, "r+b") as f:
        f.truncate(tlm.stat().st_size - 5)
    with open(path, "r+b") as f:
        f.truncate(path.stat().st_size - 3)
    run = runlog.read_run_log(path)
    assert run.telemetry.size == 17 and run.partial_bytes == runlog.RECORD_BYTES - 5
    assert [e["kind"] for e in run.events] == ["sync"]


def test_a_killed_writer_leaves_a_readable_log(tmp_path):
    """SIGKILL of the process writing the log (what a killed host leaves behind)."""
    path = tmp_path / "k.jsonl"
    code = ("import sys, time\n"
            "from spindle_sync.runlog import TelemetryLog\n"
            f"log = TelemetryLog({str(path)!r}, header={{'program': 'x'}})\n"
            "log.event('started')\n"
            "for k in range(100000):\n"
            "    log.add({'first_seq': 9 * k, 'overflow_count': 0, 'decimation': 1,\n"
            "             'records': [(9 * k + i, 0.5, 1.0, 1.0, 0.0, 0, 3, 0) for i in range(9)]})\n"
            "    if k == 100: print('go', flush=True)\n"
            "    time.sleep(0.0005)\n")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "go"
    time.sleep(0.1)
    os.kill(p.pid, signal.SIGKILL)
    p.wait(timeout=10)
    run = runlog.read_run_log(path)
    ticks = run.telemetry["tick"]
    assert ticks.size >= 909 and np.array_equal(ticks, np.arange(ticks.size))
    assert run.events[0]["kind"] == "started"


def test_microsecond_times_unwrap_past_2_to_the_32(tmp_path, monkeypatch):
    """Arrival times are u32 microseconds since the log began: they wrap after 71.6 min, and
    the reader unwraps them (a long program is read right)."""
    log = runlog.TelemetryLog(str(tmp_path / "w.jsonl"), header={"program": "x"})
    real = time.monotonic
    skip_s = (1 << 32) * 1e-6 - 0.05               # 50 ms before the first wrap
    monkeypatch.setattr(runlog.time, "monotonic", lambda: real() + skip_s)
    for k in range(6):
        log.add(_msg(k, 1, tick0=k))
        time.sleep(0.02)
    log.close()
    t = runlog.read_run_log(tmp_path / "w.jsonl").telemetry["host_time_s"]
    assert np.all(np.diff(t) > 0)
    assert abs(t[-1] - (real() + skip_s)) < 5.0       # past 2**32 us, not wrapped back


@pytest.mark.parametrize("content,words", [
    (b'{"kind": "header"}\n', "no header with the program"),
    (b"not json\n", "not a JSON line"),
])
def test_not_a_run_log_is_said_in_words(tmp_path, content, words):
    p = tmp_path / "x.jsonl"
    p.write_bytes(content)
    with pytest.raises(runlog.RunLogError, match=words):
        runlog.read_run_log(p)


def test_never_written_over_a_directory(tmp_path):
    with pytest.raises(ValueError, match="not a regular file"):
        runlog.TelemetryLog(str(tmp_path))
    assert os.listdir(tmp_path) == []                 # nothing made on the way


def test_a_missing_or_foreign_telemetry_file_is_said_in_words(tmp_path):
    p = tmp_path / "y.jsonl"
    p.write_text('{"kind": "header", "program": "x", "telemetry": "y.tlm"}\n')
    with pytest.raises(runlog.RunLogError, match="cannot be read"):
        runlog.read_run_log(p)
    (tmp_path / "y.tlm").write_bytes(struct.pack("<8sI", b"GIF89a\x00\x00", 0))
    with pytest.raises(runlog.RunLogError, match="not a piezoturn telemetry file"):
        runlog.read_run_log(p)
