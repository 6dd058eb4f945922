"""The daemon's sim backend replaying a dry run (``piezoturn-rtd --replay``): one executable
semantics (issue 10).

The dry run of ``examples/elliptical-disk.ngc`` (M150 stand-off and plunge, the M154 ellipse at
full gain, M155, M159, the M151 micro-retract) records what its tick read every tick; the
daemon, spawned on a pty like every daemon test and given the same configuration blob
(``config_blob_from_setup`` of the same loop set-up and plant) and schedule over the link, runs
its own tick and plant on that record.  Its command, every tick of the run, is the dry run's,
bit for bit; one count changed in the record changes the daemon's command from that tick on
(the comparison can fail).
"""

import subprocess
import struct
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from actuator_rt import _rtcore
from actuator_rt.nonlinear_plant import NonlinearPlant
from actuator_rt.replay import IN_DTYPE, read_replay_output, write_replay
from actuator_rt.schedule import OpKind
from spindle_sync import rtclient as rc
from spindle_sync.dryrun import DryRunOptions, run_dry
from spindle_sync.prepare import prepare

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "elliptical-disk.ngc"


@dataclass
class Disk:
    prepared: object
    options: DryRunOptions
    result: object
    blob: bytes

    @property
    def columns(self) -> dict:
        """The replay input of the dry run: what its tick read, and the force on its plant."""
        return {**self.result.tick_inputs, "force_n": self.result.force_n}


@pytest.fixture(scope="module")
def disk():
    prepared = prepare(EXAMPLE.read_text(), filename=EXAMPLE.name)
    options = DryRunOptions(record_tick_inputs=True)
    result = run_dry(prepared, options)
    assert result.finished and int(result.fault.max()) == 0
    # the one set-up: the blob the live run downloads (spindle_sync.livejob), without the blank
    # (the replay brings the dry run's force on the tool)
    blob = rc.config_blob_from_setup(prepared.setup,
                                     plant=NonlinearPlant(prepared.actuator, seed=options.seed),
                                     repetitive=options.repetitive)
    return Disk(prepared, options, result, blob)


def _replay(tmp_path, disk: Disk, columns: dict, name: str):
    """The daemon on a recorded world: configure, arm and start as the live run does, then
    wait until every record has been played; returns its output and the tick (since the
    configuration) at which it had taken the schedule."""
    src, dst = tmp_path / f"{name}.ptri", tmp_path / f"{name}.ptro"
    write_replay(src, columns)
    dp = rc.DaemonProcess(rate_hz=1.0 / disk.result.dt_s,
                          args=("--replay", str(src), "--replay-out", str(dst)))
    client = rc.connect(dp.port, daemon=dp)
    try:
        cfg = client.upload(disk.blob, "config")
        sched = client.upload(disk.prepared.schedule.schedule.to_bytes(), "schedule")
        # a long silence timeout: on this loaded machine the host may pause, the link must not
        # fault the run (a fault would be a different command, not a different tick)
        client.configure(silence_timeout_ms=20000, decimation=0, config=cfg)
        client.arm(sched)
        client.start(sched[1])
        records = len(columns["encoder_count"])
        deadline = time.monotonic() + 10.0 + 2.0 * records * disk.result.dt_s
        while client.control("replay")["played"] < records:
            assert time.monotonic() < deadline, "the replay did not finish"
            time.sleep(0.1)
    finally:
        client.close()
        dp.stop()
    assert dp.proc.returncode == 0, dp.stderr_lines
    out = read_replay_output(dst)
    # the first tick on the schedule: an empty schedule is done, this one's first op pends
    return out, int(np.argmax(out["done"] == 0))


def _first_op_may_begin(disk: Disk) -> int:
    """The first tick at which the CNC has reached the schedule's first op (none can begin
    before)."""
    first = disk.prepared.schedule.schedule.records()[0].sync_index
    return int(np.argmax(disk.result.tick_inputs["cnc_sync_index"] >= first))


def test_the_daemon_replaying_a_dry_run_commands_what_the_dry_run_commanded(tmp_path, disk):
    res = disk.result
    out, start = _replay(tmp_path, disk, disk.columns, "disk")
    # the daemon's tick k is the dry run's tick k: both count from the configuration, and the
    # daemon's schedule arrived (start) before the player, P ticks ahead, could begin an op
    preview = disk.prepared.setup.preview_ticks
    assert start + preview < _first_op_may_begin(disk)
    assert len(out) == res.ticks
    # bit for bit over the whole run, raw IEEE-754 doubles
    same = out["u_v"].view(np.uint64) == res.u_v.view(np.uint64)
    print(f"ticks compared {len(out)}, schedule taken at daemon tick {start}, first op may "
          f"begin at {_first_op_may_begin(disk)}; identical {int(same.sum())}; command "
          f"{res.u_v.min():.1f}..{res.u_v.max():.1f} V")
    assert same.all(), f"first difference at tick {int(np.flatnonzero(~same)[0])}"
    assert np.array_equal(out["fault"], res.fault)
    # the run compared is the whole program: the ellipse at full gain, the M151 retract
    kinds = [r.kind for r in disk.prepared.schedule.schedule.records()]
    assert OpKind.PROFILE_ON in kinds and OpKind.RETRACT in kinds
    assert np.count_nonzero(res.ideal_gain == 1.0) > 1000
    assert res.u_v.max() - res.u_v.min() > 400.0


def test_one_count_changed_changes_the_daemons_command_from_that_tick_on(tmp_path, disk):
    """The comparison above can fail: the same record with one encoder count one higher, in
    the middle of the ellipse (the record cut 2,000 ticks later), gives the dry run's command
    up to that tick and another one from it on."""
    res = disk.result
    k = int(np.flatnonzero(res.ideal_gain == 1.0)[500])
    cols = {name: np.array(v[:k + 2000]) for name, v in disk.columns.items()}
    cols["encoder_count"][k] += 1
    out, _ = _replay(tmp_path, disk, cols, "perturbed")
    differs = np.flatnonzero(out["u_v"].view(np.uint64) != res.u_v[:k + 2000].view(np.uint64))
    print(f"one count changed at tick {k}: first difference at {differs[:1]}, "
          f"{differs.size} of the 2,000 ticks from it on differ")
    assert differs.size > 0 and differs[0] == k


def _daemon_refuses(tmp_path, data: bytes) -> str:
    path = tmp_path / "bad.ptri"
    path.write_bytes(data)
    p = subprocess.run([rc.find_daemon(), "--port", "none", "--control", "none",
                        "--replay", str(path)], capture_output=True, text=True, timeout=30)
    assert p.returncode == 2 and p.stdout == ""
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"piezoturn-rtd: --replay {path}: ")
    return lines[0]


def _good(n: int = 3) -> bytes:
    rec = np.zeros(n, dtype=IN_DTYPE)
    head = struct.pack("<4sHHII", _rtcore.REPLAY_IN_MAGIC.encode(), _rtcore.REPLAY_VERSION,
                       IN_DTYPE.itemsize, n, 0)
    return head + rec.tobytes()


def test_a_bad_replay_file_is_refused_with_its_reason(tmp_path):
    good = _good()
    nan_z = bytearray(good)
    nan_z[16 + 32 + 16:16 + 32 + 24] = struct.pack("<d", float("nan"))     # record 1's z_mm
    for data, words in ((b"PTRO" + good[4:], "not a replay input (magic PTRI missing)"),
                        (good[:4] + struct.pack("<H", 9) + good[6:], "replay version 9"),
                        (good[:6] + struct.pack("<H", 24) + good[8:], "records of 24 bytes"),
                        (good[:8] + struct.pack("<I", 0) + good[12:], "0 records, expected 1"),
                        (good[:-1], "truncated: 3 records announced, 2 there"),
                        (good + b"\0", "bytes after the last of its 3 records"),
                        (bytes(nan_z), "record 1: z_mm and force_n must be finite"),
                        (good[:10], "shorter than the 16-byte header")):
        assert words in _daemon_refuses(tmp_path, data)
    p = subprocess.run([rc.find_daemon(), "--port", "none", "--replay-out", "x"],
                       capture_output=True, text=True, timeout=30)
    assert p.returncode == 2 and "--replay-out needs --replay FILE" in p.stderr


def test_a_replay_takes_no_spindle_commands_and_no_workpiece(tmp_path, disk):
    """The record is the spindle, the encoder and the CNC: their control commands are refused
    with that reason, and so is a configuration with a blank (the record brings the force)."""
    from spindle_sync.surface import WorkpieceSurface
    src = tmp_path / "r.ptri"
    src.write_bytes(_good())
    dp = rc.DaemonProcess(args=("--replay", str(src), "--verbose"))
    client = rc.connect(dp.port, daemon=dp)
    try:
        for line in ("sync 1", "speed_rpm 1280", "tool away", "drop_index 1"):
            with pytest.raises(rc.RtError, match="the replay gives the spindle"):
                dp.control(line)
        assert client.control("replay")["records"] == 3
        with_blank = rc.config_blob_from_setup(
            disk.prepared.setup, plant=NonlinearPlant(disk.prepared.actuator, seed=1),
            surface=WorkpieceSurface(40.0, bins_per_rev=64, n_stations=2))
        cfg = client.upload(with_blank, "config")
        with pytest.raises(rc.RtError, match="bad_value"):
            client.configure(config=cfg)
    finally:
        client.close()
        dp.stop()
    assert any("a configuration for a replay has no workpiece" in s for s in dp.stderr_lines)
