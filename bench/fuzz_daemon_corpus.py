"""Seed inputs of the daemon's libFuzzer target (``actuator_rt/daemon/fuzz/fuzz_session.c``).

Each seed is a whole host session in the target's operation format (see the C file): hello, a
configuration upload for the bundled lathe actuator (the sim plant included), configure, a
schedule upload, arm, the CNC's spindle speed and sync point, start, ticks, faults (abort,
e-stop, sensor), clears, a reconfiguration, and some broken frames.  From these the fuzzer
mutates its way into every state of the session instead of knocking at its first message.

Usage: ``python bench/fuzz_daemon_corpus.py [--out actuator_rt/daemon/fuzz/corpus]``.
"""

from __future__ import annotations

import argparse
import struct
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import rtd_build  # noqa: E402  (bench/ helper beside this file)

from spindle_sync.link import messages as m  # noqa: E402

__all__ = ["OP_RAW", "OP_MESSAGE", "OP_TICKS", "OP_CONTROL", "seed_inputs", "main"]

OP_RAW, OP_MESSAGE, OP_TICKS, OP_CONTROL = 0, 1, 2, 3
CORPUS = Path(__file__).resolve().parents[1] / "actuator_rt" / "daemon" / "fuzz" / "corpus"


def _msg(raw: bytes) -> bytes:
    return bytes((OP_MESSAGE, len(raw))) + raw


def _ticks(ms: int) -> bytes:
    out = b""
    while ms > 0:
        k = min(ms, 255)
        out += bytes((OP_TICKS, k))
        ms -= k
    return out


def _control(line: str) -> bytes:
    return bytes((OP_CONTROL, len(line))) + line.encode("ascii")


def _schedule() -> bytes:
    from actuator_rt.schedule import Offset, PhaseSchedule, ProfileOn, Retract
    return PhaseSchedule((Offset(target_um=4.0, ramp_revs=1.0, sync_index=1),
                          ProfileOn(amplitude_pp_um=6.0, lobes=2, ramp_revs=1.0, sync_index=1),
                          Retract(retract_um=15.0, rate_um_per_s=4000.0, sync_index=2))).to_bytes()


def _upload(blob: bytes, kind: str, upload_id: int) -> bytes:
    return b"".join(_msg(x) for x in m.upload_messages(blob, upload_id=upload_id,
                                                        blob_kind=kind))


def seed_inputs() -> dict[str, bytes]:
    """The seeds, by file name."""
    cfg, sched = rtd_build.lathe_config_blob(), _schedule()
    hello = _msg(m.encode("hello", dict_version=m.DICT_VERSION, dict_crc32=m.dictionary_crc32()))
    configure = _msg(m.encode("configure", host_silence_timeout_ms=500, telemetry_decimation=5,
                              config_upload_id=11, config_crc32=m.blob_crc32(cfg)))
    clear = _msg(m.encode("configure", host_silence_timeout_ms=500, telemetry_decimation=5,
                          config_upload_id=0, config_crc32=0))
    arm = _msg(m.encode("arm", schedule_upload_id=22, schedule_crc32=m.blob_crc32(sched)))
    start = _msg(m.encode("start", schedule_crc32=m.blob_crc32(sched)))
    status = _msg(m.encode("status_request"))
    abort = _msg(m.encode("abort", reason=0))
    link_control = _msg(m.encode("control", ref=1, text=b"sync 1"))
    setup = (hello + _ticks(5) + _upload(cfg, "config", 11) + configure + _ticks(5)
             + _upload(sched, "schedule", 22) + arm + _control("speed_rpm 1280")
             + _control("tool 19.995 -1.0 0.005 0"))         # the tool in the blank: it cuts
    run = setup + link_control + start + _ticks(600) + status
    bad_frame = bytes((OP_RAW, 12)) + bytes.fromhex("0c000011deadbeef00112233")
    return {
        "hello": hello + _ticks(10) + status,
        "configure": hello + _upload(cfg, "config", 11) + configure + _ticks(50) + status,
        "run_to_done": run + _control("sync 2") + _ticks(200) + status,
        "abort_clear_twice": run + abort + _ticks(100) + clear + _ticks(50) + abort
        + _ticks(100) + clear + _ticks(50) + status,
        "estop_sensor": run + _control("estop 1") + _ticks(50) + clear + _control("estop 0")
        + _ticks(20) + clear + _control("sensor_fault 1") + _ticks(50)
        + _control("sensor_fault 0") + clear + _ticks(50),
        "drop_index": run + _control("drop_index 1") + _ticks(300) + clear,
        "reconfigure_while_running": run + configure + _ticks(20) + status,
        "broken_frames": hello + bad_frame + bytes((OP_RAW, 4)) + b"\x7e\x7e\x07\x00" + status
        + _msg(b"\x99\x01\x02") + _msg(struct.pack("<BHI", 0x02, 1, 2)),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=CORPUS, help="corpus directory")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for name, data in seed_inputs().items():
        (args.out / name).write_bytes(data)
        print(f"{args.out / name}: {len(data)} bytes")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
