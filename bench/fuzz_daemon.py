"""Fuzz the real-time daemon itself: the sanitized ``piezoturn-rtd`` binary over a pty, and the
coverage-guided libFuzzer target of its session.

**Link fuzz (default).**  Builds ``piezoturn-rtd`` under ASan and UBSan (``bench/rtd_build.py``),
spawns it (sim backend, 5 kHz) and plays a host that means harm: after a real session has
configured, armed and started a schedule, it writes a seeded mix of frames into the line --
valid DATA frames carrying random messages of the dictionary with random field values (they
reach the session's handlers), DATA frames of random bytes, datagrams, ACK/NAK, new sessions
(RST), duplicates and frames out of order, frames with flipped bits, garbage bytes -- and now
and then a real configure/arm/start sequence, so the fuzz meets every state.  Every few hundred
frames the daemon must still answer on its control channel; at the end a fresh host session
must work (hello, status), the daemon must exit 0 in the safe state, and its stderr must hold
no sanitizer report.  Prints::

    daemon_fuzz_frames=100000 bytes=... seconds=... probes=... sanitizer_findings=0 exit=0 ok=1

**libFuzzer (``--libfuzzer``).**  Builds ``actuator_rt/daemon/fuzz/fuzz_session.c`` with clang
(``-fsanitize=fuzzer,address,undefined``) and runs it on a copy of the corpus in
``actuator_rt/daemon/fuzz/corpus`` (``bench/fuzz_daemon_corpus.py`` writes the seeds) for
``--seconds`` or ``--runs``; prints ``libfuzzer_runs=... cov=... ok=1``.

Usage::

    python bench/fuzz_daemon.py                      # 100,000 frames into the sanitized daemon
    python bench/fuzz_daemon.py --frames 5000 --seed 3
    python bench/fuzz_daemon.py --libfuzzer --seconds 60
"""

from __future__ import annotations

import argparse
import os
import random
import re
import select
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import rtd_build  # noqa: E402  (bench/ helper beside this file)

from spindle_sync.link import framing as fr  # noqa: E402
from spindle_sync.link import messages as m  # noqa: E402

__all__ = ["DaemonFuzzResult", "fuzz_daemon", "run_libfuzzer", "seed_states", "CORPUS"]


@dataclass
class DaemonFuzzResult:
    """Outcome of one link fuzz run."""
    frames: int = 0
    bytes_sent: int = 0
    probes: int = 0
    seconds: float = 0.0
    findings: tuple = ()
    exit_code: int | None = None
    final_session_ok: bool = False
    answers: dict | None = None

    @property
    def ok(self) -> bool:
        return not self.findings and self.exit_code == 0 and self.final_session_ok


def _random_fields(rng: random.Random, spec: m.MessageSpec) -> dict:
    out = {}
    for f in spec.fields:
        if f.fmt == "bytes":
            out[f.name] = rng.randbytes(rng.randint(0, 40))
        elif f.fmt == "records":
            out[f.name] = []
        else:
            bits = {"B": 8, "H": 16, "I": 32, "i": 31, "f": 0}[f.fmt]
            out[f.name] = (rng.uniform(-1e3, 1e3) if bits == 0 else
                           rng.choice((0, 1, rng.getrandbits(bits), (1 << bits) - 1)))
    return out


class _Host:
    """A raw host on the pty: frames made by hand, sequence numbers tracked."""

    def __init__(self, fd: int, rng: random.Random):
        self.fd, self.rng = fd, rng
        self.seq = 0
        self.frames = 0
        self.bytes = 0
        self._decoder = fr.Decoder()
        self.rx_next = 0        # acknowledged to the daemon, so that its answers keep flowing
        self.answers: dict[str, int] = {}
        """The daemon's reliable messages by name: proof that the fuzz reached its handlers."""

    def drain(self) -> None:
        while select.select([self.fd], [], [], 0)[0]:
            try:
                data = os.read(self.fd, 65536)
            except OSError:
                return
            if not data:
                return
            for f in self._decoder.feed(data):
                if f.kind == fr.KIND_DATA and f.seq == self.rx_next:
                    self.rx_next = (self.rx_next + 1) & 0xFF
                if f.kind == fr.KIND_RST_ACK:
                    self.rx_next = 0
                if f.kind == fr.KIND_DATA and f.payload:
                    spec = m.BY_ID.get(f.payload[0])
                    name = spec.name if spec else f"0x{f.payload[0]:02x}"
                    self.answers[name] = self.answers.get(name, 0) + 1

    def write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            self.drain()
            if select.select([], [self.fd], [], 0.05)[1]:
                try:
                    view = view[os.write(self.fd, view):]
                except BlockingIOError:
                    pass
        self.bytes += len(data)

    def frame(self, kind: int, payload: bytes = b"", *, seq: int | None = None) -> bytes:
        if kind == fr.KIND_DATA and seq is None:
            seq, self.seq = self.seq, (self.seq + 1) & 0xFF
        self.frames += 1
        return fr.encode_frame(kind, seq=seq or 0,
                               ack=0 if kind in (fr.KIND_RST, fr.KIND_RST_ACK) else self.rx_next,
                               payload=payload)

    def reset(self) -> None:
        self.seq = 0
        self.write(self.frame(fr.KIND_RST, self.rng.getrandbits(32).to_bytes(4, "little")))

    def send(self, raw: bytes) -> None:
        self.write(self.frame(fr.KIND_DATA, raw))


def _session(host: _Host, cfg: bytes, sched: bytes) -> None:
    """A real host session: hello, uploads, configure, arm, spindle, sync, start."""
    host.reset()
    time.sleep(0.01)
    host.send(m.encode("hello", dict_version=m.DICT_VERSION, dict_crc32=m.dictionary_crc32()))
    for raw in m.upload_messages(cfg, upload_id=101, blob_kind="config"):
        host.send(raw)
    host.send(m.encode("configure", host_silence_timeout_ms=2000, telemetry_decimation=10,
                       config_upload_id=101, config_crc32=m.blob_crc32(cfg)))
    for raw in m.upload_messages(sched, upload_id=202, blob_kind="schedule"):
        host.send(raw)
    host.send(m.encode("arm", schedule_upload_id=202, schedule_crc32=m.blob_crc32(sched)))
    host.send(m.encode("control", ref=1, text=b"speed_rpm 1280"))
    host.send(m.encode("control", ref=2, text=b"sync 1"))
    host.send(m.encode("control", ref=3, text=b"tool 19.995 -1.0 0.005 0"))  # in the blank
    host.send(m.encode("start", schedule_crc32=m.blob_crc32(sched)))


def _mutant(host: _Host, rng: random.Random) -> bytes:
    r = rng.random()
    senders = [s for s in m.MESSAGES if s.sender == "host"]
    if r < 0.40:
        spec = rng.choice(senders)
        try:
            raw = m.encode(spec.name, **_random_fields(rng, spec))
        except m.MessageError:
            raw = bytes((spec.msg_id,))
        return host.frame(fr.KIND_DATA if spec.delivery == "reliable" else fr.KIND_DGRAM, raw)
    if r < 0.50:
        return host.frame(fr.KIND_DATA, rng.randbytes(rng.randint(1, fr.MAX_PAYLOAD)))
    if r < 0.58:
        return host.frame(fr.KIND_DGRAM, rng.randbytes(rng.randint(1, 60)))
    if r < 0.66:
        return host.frame(rng.choice((fr.KIND_ACK, fr.KIND_NAK)))
    if r < 0.74:            # out of order or a duplicate
        return host.frame(fr.KIND_DATA, bytes((m.BY_NAME["status_request"].msg_id,)),
                          seq=(host.seq + rng.randint(-9, 9)) & 0xFF)
    if r < 0.90:            # bits flipped in a frame that was valid
        raw = bytearray(host.frame(fr.KIND_DATA, bytes((0x23,)), seq=host.seq))  # no seq used
        for _ in range(rng.randint(1, 6)):
            raw[rng.randrange(len(raw))] ^= 1 << rng.randrange(8)
        return bytes(raw)
    if r < 0.97:
        host.frames += 1
        return rng.randbytes(rng.randint(1, 80))
    host.seq = 0
    return host.frame(fr.KIND_RST, rng.getrandbits(32).to_bytes(4, "little"))


def _probe(dp) -> bool:
    try:
        st = dp.daemon_status(timeout_s=10.0)
    except Exception:       # noqa: BLE001 - a dead daemon is the finding
        return False
    return 0 <= st["state"] <= 5


def fuzz_daemon(frames: int, *, seed: int = 1, workdir=None, executable=None) -> DaemonFuzzResult:
    """Run the link fuzz (see the module docstring)."""
    from actuator_rt.schedule import Offset, PhaseSchedule, ProfileOn
    from spindle_sync import rtclient as rc
    cfg = rtd_build.lathe_config_blob("rst+zpetc")
    sched = PhaseSchedule((Offset(target_um=3.0, ramp_revs=1.0, sync_index=1),
                           ProfileOn(amplitude_pp_um=8.0, lobes=2, sync_index=1))).to_bytes()
    tmp = tempfile.mkdtemp() if workdir is None else str(workdir)
    exe = executable or rtd_build.build_sanitized_daemon(tmp)
    rng = random.Random(seed)
    res = DaemonFuzzResult()
    dp = rc.DaemonProcess(rate_hz=5000, executable=str(exe), args=("--no-mlock",),
                          env=rtd_build.sanitized_env())
    t0 = time.monotonic()
    try:
        host = _Host(dp.port.fd, rng)
        _session(host, cfg, sched)
        n_since = 0
        while host.frames < frames:
            host.write(_mutant(host, rng))
            n_since += 1
            if n_since >= 500:
                n_since = 0
                res.probes += 1
                if not _probe(dp):
                    break
                if rng.random() < 0.2:
                    _session(host, cfg, sched)
        host.drain()
        res.frames, res.bytes_sent, res.answers = host.frames, host.bytes, dict(host.answers)
        # a proper host afterwards: the daemon still works (a new session, hello, status)
        client = rc.connect(dp.port, daemon=dp, connect_timeout_s=5.0)
        res.final_session_ok = 0 <= client.status()["state"] <= 5
        client.close(close_telemetry=False)
    except rc.RtError as exc:
        print(f"fuzz_daemon: {exc}", file=sys.stderr)
    finally:
        res.seconds = time.monotonic() - t0
        try:
            dp.stop(timeout_s=60.0)
        except rc.RtError as exc:
            print(f"fuzz_daemon: {exc}", file=sys.stderr)
        res.exit_code = dp.proc.returncode
        res.findings = tuple(rtd_build.sanitizer_findings(dp.stderr_lines))
        if workdir is None:
            shutil.rmtree(tmp, ignore_errors=True)
    return res


CORPUS = Path(__file__).resolve().parents[1] / "actuator_rt" / "daemon" / "fuzz" / "corpus"


def seed_states(exe) -> dict[str, str]:
    """What each seed of the corpus reaches when the target runs it alone (its trace line)."""
    out = {}
    for seed in sorted(CORPUS.iterdir()):
        r = subprocess.run([str(exe), str(seed)], capture_output=True, text=True,
                           env=dict(rtd_build.sanitized_env(), FUZZ_SESSION_TRACE="1"))
        line = [ln for ln in r.stderr.splitlines() if ln.startswith("fuzz_session: state")]
        out[seed.name] = line[-1] if line and r.returncode == 0 else f"exit {r.returncode}"
    return out


def run_libfuzzer(*, seconds: float | None = None, runs: int | None = None, workdir=None,
                  exe=None) -> dict:
    """Build (unless ``exe`` is given) and run the libFuzzer target on a copy of the corpus;
    returns its figures."""
    corpus = CORPUS
    tmp = Path(tempfile.mkdtemp() if workdir is None else workdir)
    exe = exe or rtd_build.build_session_fuzzer(tmp)
    work = tmp / "corpus"
    shutil.copytree(corpus, work, dirs_exist_ok=True)
    cmd = [str(exe), str(work), f"-artifact_prefix={tmp}/", "-print_final_stats=1"]
    if seconds is not None:
        cmd.append(f"-max_total_time={int(seconds)}")
    if runs is not None:
        cmd.append(f"-runs={int(runs)}")
    out = subprocess.run(cmd, capture_output=True, text=True, env=rtd_build.sanitized_env())
    text = out.stderr
    done = re.findall(r"#(\d+)\s+DONE\s+cov: (\d+)", text) or re.findall(r"#(\d+).*?cov: (\d+)",
                                                                        text)
    stat = re.search(r"stat::number_of_executed_units:\s*(\d+)", text)
    crashes = sorted(p.name for p in tmp.glob("crash-*")) + sorted(p.name for p in
                                                                   tmp.glob("leak-*"))
    result = {"runs": int(stat.group(1)) if stat else (int(done[-1][0]) if done else 0),
              "cov": int(done[-1][1]) if done else 0, "exit": out.returncode,
              "crashes": crashes, "tail": text.strip().splitlines()[-5:]}
    if workdir is None:
        shutil.rmtree(tmp, ignore_errors=True)
    return result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100_000, help="frames into the daemon")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--libfuzzer", action="store_true", help="run the libFuzzer target instead")
    ap.add_argument("--seconds", type=float, default=None, help="libFuzzer: run this long")
    ap.add_argument("--runs", type=int, default=None, help="libFuzzer: this many inputs")
    args = ap.parse_args(argv)
    if args.libfuzzer:
        r = run_libfuzzer(seconds=args.seconds if args.runs is None else None,
                          runs=args.runs if args.runs is not None else
                          (None if args.seconds else 20000))
        ok = r["exit"] == 0 and not r["crashes"]
        print(f"libfuzzer_runs={r['runs']} cov={r['cov']} crashes={len(r['crashes'])} "
              f"exit={r['exit']} ok={int(ok)}")
        if not ok:
            print("\n".join(r["tail"]), file=sys.stderr)
        return 0 if ok else 1
    r = fuzz_daemon(args.frames, seed=args.seed)
    print(f"daemon_fuzz_frames={r.frames} bytes={r.bytes_sent} seconds={r.seconds:.1f} "
          f"probes={r.probes} sanitizer_findings={len(r.findings)} exit={r.exit_code} "
          f"final_session={int(r.final_session_ok)} ok={int(r.ok)}")
    print("daemon answers: " + ", ".join(f"{k}={v}" for k, v in sorted((r.answers or {}).items())))
    for line in r.findings[:10]:
        print(line, file=sys.stderr)
    return 0 if r.ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
