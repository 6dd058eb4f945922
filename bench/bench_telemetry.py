"""Full-rate telemetry from the real-time daemon: every tick's record, for a minute, none lost.

Spawns ``piezoturn-rtd`` at 5 kHz on a pty (sim backend, lathe actuator), configures it with
telemetry decimation 1 (a record every tick), lets it run and counts what arrives: records,
sequence gaps on the line (``lost_on_line``) and the daemon's own overflow counter (records it
could not queue because the link was full).  The records go into the run log of ``piezoturn
run`` (``spindle_sync.runlog``: binary records beside a JSON-lines file of events); its size
per record is printed beside what the same records took as the JSON lines of the earlier log
format (measured on the same records in this run).  Prints::

    telemetry_records=... drops=0 lost_on_line=0 overflow=0 ticks_due=... missed_ticks=... seconds=60 rate_hz=5000
    telemetry_bytes_per_record=32.0 jsonl_bytes_per_record=... ratio=... mb_per_10_min=...

Usage: ``python bench/bench_telemetry.py [--seconds 60] [--rate-hz 5000]``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import rtd_build  # noqa: E402  (bench/ helper beside this file)

from spindle_sync import rtclient as rc  # noqa: E402
from spindle_sync.runlog import telemetry_header_bytes  # noqa: E402


class _JsonPeer(rc.TelemetryLog):
    """The run log, also counting what each message took as a JSON line of the earlier log
    format (the peer the binary records are compared with)."""

    def __post_init__(self):
        super().__post_init__()
        self.jsonl_bytes = 0

    def add(self, fields):
        super().add(fields)
        self.jsonl_bytes += len(json.dumps(
            {"first_seq": fields["first_seq"], "overflow_count": fields["overflow_count"],
             "decimation": fields["decimation"], "host_time_s": round(time.monotonic(), 6),
             "records": [list(r[:7]) for r in fields["records"]]})) + 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="how long to stream, s")
    ap.add_argument("--rate-hz", type=float, default=5000.0, help="loop rate, Hz")
    args = ap.parse_args(argv)

    blob = rtd_build.lathe_config_blob("rst")
    with tempfile.TemporaryDirectory() as tmp:
        dp = rc.DaemonProcess(rate_hz=args.rate_hz)
        log = _JsonPeer(str(Path(tmp) / "telemetry.jsonl"), header={"program": "bench"})
        client = rc.connect(dp.port, daemon=dp, telemetry=log)
        try:
            cfg = client.upload(blob, "config")
            client.configure(silence_timeout_ms=500, decimation=1, config=cfg)
            dp.control("speed_rpm 1280")
            time.sleep(1.0)                                   # settle: count from here on
            r0, lost0, ov0 = log.records, log.lost_on_line, log.overflow
            missed0 = dp.latency()["missed_ticks"]
            t0 = time.monotonic()
            time.sleep(args.seconds)
            elapsed = time.monotonic() - t0
            records = log.records - r0
            lost = log.lost_on_line - lost0
            overflow = log.overflow - ov0
            missed = dp.latency()["missed_ticks"] - missed0
        finally:
            client.close()
            dp.stop()
            log.close()
        tlm_bytes = os.path.getsize(log.tlm_path) - telemetry_header_bytes(log.tlm_path)
    expected = int(round(elapsed * args.rate_hz))
    # every tick the loop ran sends one record; ticks the machine made it skip (missed deadlines,
    # counted by the daemon) send none, and a few records are still in flight at the end
    print(f"telemetry_records={records} drops={lost + overflow} lost_on_line={lost} "
          f"overflow={overflow} ticks_due={expected} missed_ticks={missed} "
          f"seconds={elapsed:.1f} rate_hz={args.rate_hz:g}")
    per_record = tlm_bytes / max(log.records, 1)
    jsonl = log.jsonl_bytes / max(log.records, 1)
    print(f"telemetry_bytes_per_record={per_record:.1f} jsonl_bytes_per_record={jsonl:.1f} "
          f"ratio={jsonl / per_record:.1f} mb_per_10_min="
          f"{per_record * args.rate_hz * 600 / 1e6:.0f} (jsonl {jsonl * args.rate_hz * 600 / 1e6:.0f})")
    print(f"machine: {rc.machine_description()}")
    return 0 if lost == 0 and overflow == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
