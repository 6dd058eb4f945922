"""Host side of the real-time daemon ``piezoturn-rtd``: start or connect it, configure it, upload
and run a schedule, keep it alive with heartbeats and log its telemetry.

* :func:`config_blob` packs the loop's download blocks into the daemon's configuration blob
  (layout ``PTCF``, ``docs/daemon.md``); :func:`config_blob_from_setup` builds it from the
  controller designs, the actuator and (for the sim backend) the plant.
* :class:`DaemonProcess` spawns the daemon on a fresh pty and talks to its control channel
  (the sim backend's spindle speed, sync index, e-stop, sensor faults; latency reports).
* :class:`RtClient` runs the session of ``docs/protocol.md`` over a
  :class:`spindle_sync.link.transport.Link`: :meth:`~RtClient.hello` (dictionary check),
  :meth:`~RtClient.upload` (chunked, CRC echoed), :meth:`~RtClient.configure`,
  :meth:`~RtClient.arm`, :meth:`~RtClient.start`, :meth:`~RtClient.abort`,
  :meth:`~RtClient.status`, :meth:`~RtClient.control` (the daemon's control channel over the
  link); heartbeats every 100 ms; telemetry into a :class:`~spindle_sync.runlog.TelemetryLog`
  (the binary run log, re-exported here).
* Everything that goes wrong is an :class:`RtError` whose message says, in plain words, what
  happened and its likely cause.

Examples
--------
>>> blob = config_blob(np.zeros(22), 1, [1.0, 0.0, 0.0, 0.0, 0.0])
>>> blob[:4], len(blob)               # header 12 + (8 + 22 * 8) + (8 + 5 * 8)
(b'PTCF', 244)
>>> describe_status({"state": 5, "fault": 1})
'safe, fault link_loss'
"""

from __future__ import annotations

import json
import os
import queue
import shutil
import struct
import subprocess
import sys
import sysconfig
import threading
import time
import tty
import zlib
from pathlib import Path

import numpy as np

from spindle_sync.link import messages as msg
from spindle_sync.link.transport import FdPort, Link, LinkLost, LinkTiming
from spindle_sync.runlog import TelemetryLog

__all__ = ["CONFIG_MAGIC", "BLOCK_LOOP", "BLOCK_FEEDBACK", "BLOCK_ZPETC", "BLOCK_REPETITIVE",
           "BLOCK_PLANT", "BLOCK_OPTIONS", "BLOCK_CUT", "DEFAULT_SILENCE_TIMEOUT_MS", "RtError", "config_blob",
           "config_blob_from_setup", "find_daemon", "DaemonProcess", "TelemetryLog",
           "RtClient", "describe_status", "connect", "measure_latency", "machine_description",
           "latency_line"]

CONFIG_MAGIC = b"PTCF"
CONFIG_VERSION = 1
BLOCK_LOOP, BLOCK_FEEDBACK, BLOCK_ZPETC, BLOCK_REPETITIVE, BLOCK_PLANT = 1, 2, 3, 4, 5
BLOCK_OPTIONS = 6
BLOCK_CUT = 7
DEFAULT_SILENCE_TIMEOUT_MS = 500
"""Host silence after which the daemon goes to the safe state, ms (``docs/protocol.md``)."""
HEARTBEAT_PERIOD_S = 0.1

_FAULT_WORDS = {
    "link_loss": "the daemon heard nothing from the host for longer than the silence timeout",
    "stroke_limit": "the schedule asked for a position outside the actuator's stroke",
    "slew_limit": "the schedule asked for a faster move than the actuator's slew limit",
    "amplifier_current": "the amplifier current estimate stayed above its limit",
    "sensor_range": "the position sensor reported out of range (gap, cable, or sensor fault)",
    "missing_index": "no (or a misplaced) spindle index pulse (encoder cable or index signal)",
    "deadline_overrun": "the real-time loop stalled past its deadline (machine overloaded or not "
                        "real-time)",
    "estop": "the e-stop input is active",
    "host_abort": "the host aborted the run",
}


class RtError(RuntimeError):
    """Something the daemon refused or a failure of the daemon or its link, in plain words."""


def _block(btype: int, kind: int, values) -> bytes:
    v = np.ascontiguousarray(np.asarray(values, dtype="<f8").ravel())
    return struct.pack("<HHI", btype, kind, len(v)) + v.tobytes()


def config_blob(loop_block, feedback_kind: int, feedback_block, zpetc_block=None,
                repetitive_block=None, plant_block=None, plant_seed: int = 0,
                repetitive_mode: int | None = None, cut_block=None) -> bytes:
    """Pack download blocks into the daemon's configuration blob (``PTCF``).

    Parameters
    ----------
    loop_block : array_like
        :func:`actuator_rt.rt.loop_config_block` (22 values).
    feedback_kind : int
        ``actuator_rt.rt.KIND_PID`` (1), ``KIND_RST`` (2) or ``KIND_SSF`` (3).
    feedback_block : array_like
        The feedback law's block.
    zpetc_block, repetitive_block : array_like, optional
        ZPETC prefilter, repetitive feedforward (``RepetitiveFeedforward.to_block()``).
    plant_block : array_like, optional
        :func:`actuator_rt.rt.plant_block` (35 values): the plant of the sim backend.
    plant_seed : int
        Noise seed of the simulated plant, 0..2**53.
    repetitive_mode : int, optional
        ``actuator_rt.rt.REP_LEARN_ALWAYS`` (0, the daemon's default) or
        ``REP_LEARN_IN_PROFILE`` (1): the options block.
    cut_block : array_like, optional
        The workpiece the sim backend cuts (its force enters the plant):
        :meth:`spindle_sync.surface.WorkpieceSurface.download_block`, the ``LAYOUT["cut"]``
        values followed by the blank's radius per angle bin, mm.

    Returns
    -------
    bytes
    """
    if not 0 <= plant_seed < 1 << 53:
        raise ValueError(f"plant_seed must be in 0..2**53, got {plant_seed}")
    blocks = [_block(BLOCK_LOOP, 0, loop_block), _block(BLOCK_FEEDBACK, feedback_kind,
                                                        feedback_block)]
    if zpetc_block is not None:
        blocks.append(_block(BLOCK_ZPETC, 0, zpetc_block))
    if repetitive_block is not None:
        blocks.append(_block(BLOCK_REPETITIVE, 0, repetitive_block))
    if plant_block is not None:
        blocks.append(_block(BLOCK_PLANT, 0, list(np.asarray(plant_block, dtype=float))
                             + [float(plant_seed)]))
    if repetitive_mode is not None:
        blocks.append(_block(BLOCK_OPTIONS, 0, [float(repetitive_mode)]))
    if cut_block is not None:
        blocks.append(_block(BLOCK_CUT, 0, cut_block))
    return struct.pack("<4sHHI", CONFIG_MAGIC, CONFIG_VERSION, len(blocks), 0) + b"".join(blocks)


def config_blob_from_setup(setup, *, plant=None, repetitive: bool = True,
                           surface=None) -> bytes:
    """The configuration blob of a loop set-up: what ``RealTimeLoop.configure`` loads in process.

    Parameters
    ----------
    setup : actuator_rt.setup.LoopSetup
        The one set-up of the feedback law (:func:`actuator_rt.setup.loop_setup`).
    plant : NonlinearPlant, optional
        The plant for the sim backend (its seed goes along, :func:`actuator_rt.rt.plant_seed`).
    repetitive : bool
        Keep the set-up's repetitive feedforward.
    surface : spindle_sync.surface.WorkpieceSurface, optional
        A fresh blank for the sim backend to cut, with its material's force; None: no part.

    Returns
    -------
    bytes
    """
    from actuator_rt import rt
    rep = setup.repetitive if repetitive else None
    return config_blob(setup.config_block, setup.kind, setup.feedback_block, setup.zpetc_block,
                       None if rep is None else rep.to_block(),
                       None if plant is None else rt.plant_block(plant),
                       0 if plant is None else rt.plant_seed(plant),
                       repetitive_mode=setup.repetitive_mode if rep is not None else None,
                       cut_block=None if surface is None else surface.download_block())


def find_daemon() -> str:
    """Path of the ``piezoturn-rtd`` executable.

    Looked for in ``$PIEZOTURN_RTD``, beside the Python executable (the environment's scripts
    directory, where ``pip install`` puts it), on ``PATH``, and in the build directory of an
    editable install.

    Raises
    ------
    RtError
        When none is found.
    """
    env = os.environ.get("PIEZOTURN_RTD")
    candidates = [env] if env else []
    candidates += [os.path.join(sysconfig.get_path("scripts"), "piezoturn-rtd"),
                   os.path.join(os.path.dirname(sys.executable), "piezoturn-rtd"),
                   shutil.which("piezoturn-rtd")]
    try:   # editable install: the build tree next to the binding
        from actuator_rt import _rtcore
        candidates.append(str(Path(_rtcore.__file__).resolve().parent.parent / "daemon"
                              / "piezoturn-rtd"))
    except ImportError:
        pass
    for c in candidates:
        if c and os.path.isfile(c) and os.access(c, os.X_OK):
            return c
    raise RtError("cannot find the real-time daemon piezoturn-rtd. Likely cause: the package "
                  "was installed without its compiled parts; reinstall with `pip install .`, or "
                  "set PIEZOTURN_RTD to the executable.")


class DaemonProcess:
    """A ``piezoturn-rtd`` started by this program on a new pty.

    Parameters
    ----------
    rate_hz : float
        Tick rate.
    args : sequence of str
        Further daemon options (``--priority 0``, ``--stall-fault-us 20000``, ...).
    executable : str, optional
        Default :func:`find_daemon`.
    ready_timeout_s : float
        How long to wait for the daemon's ready line.
    port : str, optional
        A line the daemon opens itself (a serial device, the far end of a proxy, ``"pty"``: it
        makes one and names it in its ready line); then no pty is made and :attr:`port` is
        None.
    env : dict, optional
        The daemon's environment (default this program's; a sanitized build gets its
        options here).

    Attributes
    ----------
    ready : dict
        The daemon's ready line (``mode`` is ``"realtime"`` or ``"degraded"``).
    port : FdPort or None
        The host's end of the pty, for :class:`~spindle_sync.link.transport.Link`.
    """

    def __init__(self, *, rate_hz: float = 5000.0, args=(), executable: str | None = None,
                 ready_timeout_s: float = 10.0, port: str | None = None,
                 env: dict | None = None):
        exe = executable or find_daemon()
        if port is None:
            master, slave = os.openpty()
            tty.setraw(slave)   # raw before anyone writes: no echo, no line editing
            slave_name = os.ttyname(slave)
        else:
            master = slave = None
            slave_name = port
        cmd = [exe, "--port", slave_name, "--rate-hz", f"{rate_hz:g}", "--control", "-",
               "--parent-watch", *args]
        self.command = cmd
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, bufsize=1, env=env)
        self._events: queue.Queue = queue.Queue()
        self._stderr: list[str] = []
        self.last_event: dict[str, dict] = {}
        self._threads = [threading.Thread(target=self._read_stdout, daemon=True),
                         threading.Thread(target=self._read_stderr, daemon=True)]
        for th in self._threads:
            th.start()
        try:
            self.ready = self.wait_event("ready", ready_timeout_s)
        except RtError:
            if master is not None:
                os.close(master)
                os.close(slave)
            self.kill()
            raise
        self.port = None
        if master is not None:
            os.close(slave)
            self.port = FdPort(master)
            self.port.name = f"pty {slave_name}"

    def _read_stdout(self):
        for line in self.proc.stdout:
            try:
                ev = json.loads(line)
            except json.JSONDecodeError:
                self._stderr.append("stdout: " + line.rstrip())
                continue
            self.last_event[ev.get("event", "")] = ev
            self._events.put(ev)

    def _read_stderr(self):
        for line in self.proc.stderr:
            self._stderr.append(line.rstrip())
            del self._stderr[:-200]

    @property
    def stderr_lines(self) -> list[str]:
        """What the daemon wrote on stderr (warnings, faults), the last 200 lines."""
        return list(self._stderr)

    def exited_words(self) -> str | None:
        """Plain words when the daemon has exited, else ``None``."""
        rc = self.proc.poll()
        if rc is None:
            return None
        tail = "; ".join(self._stderr[-3:]) or "no message"
        return f"the daemon piezoturn-rtd exited with status {rc} ({tail})"

    def wait_event(self, name: str, timeout_s: float, *, key: str | None = None) -> dict:
        """Next control-channel answer whose ``event`` is ``name`` (others are dropped); with
        ``key``, an ``ok`` must also answer that command (``"set": key``): answers of commands
        sent with :meth:`control_nowait` are skipped."""
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                words = self.exited_words()
                raise RtError(words or f"the daemon did not answer '{name}' within "
                                       f"{timeout_s:.1f} s")
            try:
                ev = self._events.get(timeout=min(left, 0.1))
            except queue.Empty:
                if self.proc.poll() is not None and self._events.empty():
                    raise RtError(self.exited_words()) from None
                continue
            if ev.get("event") == name and (key is None or ev.get("set", key) == key):
                return ev
            if ev.get("event") == "error" and name == "ok" and (
                    key is None or key in str(ev.get("error", ""))
                    or str(ev.get("error", "")).startswith("expected")):
                raise RtError(f"the daemon refused a control command: {ev.get('error')}")

    def control(self, line: str, timeout_s: float = 2.0) -> dict:
        """Send one control command (``"speed_rpm 1280"``, ``"sync 3"``, ``"estop 1"``) and wait
        for its answer (it carries ``tick``, the loop's tick when the command was given)."""
        self._write(line)
        return self.wait_event("ok", timeout_s, key=line.split()[0] if line.split() else None)

    def control_nowait(self, line: str) -> None:
        """Send one control command without waiting for its answer (a spindle speed sent
        every few ms); :meth:`control` skips such answers."""
        self._write(line)
        while self._events.qsize() > 1000:      # nobody waits for them: keep the queue short
            try:
                self._events.get_nowait()
            except queue.Empty:
                break

    def _write(self, line: str) -> None:
        try:
            self.proc.stdin.write(line + "\n")
            self.proc.stdin.flush()
        except (BrokenPipeError, OSError, ValueError):
            raise RtError(self.exited_words() or "the daemon's control channel is closed") from None

    def latency(self, timeout_s: float = 5.0) -> dict:
        """The tick latency report so far (``overruns``, ``p99_us``, ``max_us``, histogram)."""
        self._write("latency")
        return self.wait_event("latency", timeout_s)

    def daemon_status(self, timeout_s: float = 2.0) -> dict:
        """The loop's state as the daemon's control channel reports it."""
        self._write("status")
        return self.wait_event("status", timeout_s)

    def stop(self, timeout_s: float = 30.0) -> dict:
        """Ask the daemon to go to the safe state and exit; returns its exit latency report."""
        if self.proc.poll() is None:
            try:
                self._write("quit")
            except RtError:
                pass
        try:
            self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.kill()
            raise RtError(f"the daemon did not exit within {timeout_s:.0f} s of 'quit'") from None
        for th in self._threads:
            th.join(timeout=2.0)
        return self.exit_report

    @property
    def exit_report(self) -> dict:
        """The daemon's report at exit: latency figures, and under ``"final"`` the state it
        left the tool in (``safe_state`` 3 = retracted to the stand-off)."""
        ev = dict(self.last_event.get("exit", {}))
        if "final" in self.last_event:
            ev["final"] = self.last_event["final"]
        return ev

    def kill(self) -> None:
        """Terminate the process (SIGTERM: it still goes safe first), then SIGKILL."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def describe_status(st: dict) -> str:
    """One line for a ``status`` (or ``command_reply``) message.

    Examples
    --------
    >>> describe_status({"state": 3, "fault": 0})
    'running'
    """
    words = msg.STATES.get(st["state"], f"state {st['state']}")
    if st.get("fault"):
        words += f", fault {msg.FAULTS.get(st['fault'], st['fault'])}"
    return words


_REPLY_OF = {"hello": "hello_reply", "configure": "configure_reply",
             "upload_begin": "upload_begin_reply", "upload_commit": "upload_result",
             "arm": "command_reply", "start": "command_reply", "abort": "command_reply",
             "status_request": "status"}


class RtClient:
    """A session with the daemon over an established :class:`Link` (initiator side).

    Parameters
    ----------
    link : Link
        Connected (``link.connect()`` done).
    daemon : DaemonProcess, optional
        When this program started the daemon: its exit is reported in plain words.
    telemetry : TelemetryLog, optional
        Where telemetry goes.
    heartbeat : bool
        Send a heartbeat every 100 ms (the daemon's silence rule counts any frame, and the
        link's keepalive already sends one every 100 ms; the heartbeat also measures the round
        trip and shows that the daemon's loop is alive).
    reply_timeout_s : float
        Longest wait for an answer.
    """

    def __init__(self, link: Link, *, daemon: DaemonProcess | None = None,
                 telemetry: TelemetryLog | None = None, heartbeat: bool = True,
                 reply_timeout_s: float = 3.0):
        self.link = link
        self.daemon = daemon
        self.telemetry = telemetry
        self.reply_timeout_s = reply_timeout_s
        self.faults: list[dict] = []
        self.errors: list[dict] = []
        self.rtt_s: float | None = None
        self.echoes = 0
        self.last_echo: dict | None = None
        self._replies: queue.Queue = queue.Queue()
        self._request_lock = threading.Lock()
        self._stop = threading.Event()
        self._lost: BaseException | None = None
        self._hb_count = 0
        self._control_ref = 0
        self._control_waiting: dict[int, queue.Queue] = {}
        self.control_errors: list[str] = []
        """Refusals of commands sent with :meth:`control_nowait`, in words."""
        self._rx = threading.Thread(target=self._receive_loop, name="rtclient-rx", daemon=True)
        self._rx.start()
        self._hb = None
        if heartbeat:
            self._hb = threading.Thread(target=self._heartbeat_loop, name="rtclient-hb",
                                        daemon=True)
            self._hb.start()

    # ---- background -------------------------------------------------------------------

    def _receive_loop(self):
        while not self._stop.is_set():
            try:
                got = self.link.recv(timeout_s=0.1)
            except LinkLost as exc:
                self._lost = exc
                self._replies.put(None)
                return
            if got is None or got.kind == "reset":
                continue
            try:
                m = msg.decode(got.payload)
            except msg.MessageError as exc:
                self.errors.append({"decode": str(exc)})
                continue
            if m.name == "telemetry":
                if self.telemetry is not None:
                    self.telemetry.add(m.fields)
            elif m.name == "heartbeat_echo":
                self.echoes += 1
                self.last_echo = m.fields
                sent_us = m.fields["host_time_us"]
                now_us = int(time.monotonic() * 1e6) & 0xFFFFFFFF
                self.rtt_s = ((now_us - sent_us) & 0xFFFFFFFF) * 1e-6
            elif m.name == "fault":
                self.faults.append({**m.fields, "host_time_s": time.monotonic()})
            elif m.name == "error" and m.fields["request_id"] == msg.BY_NAME["upload_chunk"].msg_id:
                self.errors.append(m.fields)
            elif m.name == "control_reply":
                self._control_reply(m.fields)
            else:
                self._replies.put(m)

    def _heartbeat_loop(self):
        while not self._stop.wait(HEARTBEAT_PERIOD_S):
            self._hb_count += 1
            try:
                self.link.send_datagram(msg.encode(
                    "heartbeat", counter=self._hb_count & 0xFFFFFFFF,
                    host_time_us=int(time.monotonic() * 1e6) & 0xFFFFFFFF))
            except LinkLost:
                return

    # ---- requests ---------------------------------------------------------------------

    def _lost_words(self, exc: BaseException) -> RtError:
        words = str(exc)
        if self.daemon is not None and self.daemon.exited_words():
            words = f"{self.daemon.exited_words()}; the link reported: {words}"
        return RtError(f"lost the link to the real-time daemon: {words}")

    def request(self, name: str, **fields) -> dict:
        """Send one host message and return the fields of its reply.

        Raises
        ------
        RtError
            The daemon answered ``error``, did not answer in time, or the link was lost.
        """
        want = _REPLY_OF[name]
        with self._request_lock:
            while not self._replies.empty():   # stale answers of timed-out requests
                self._replies.get_nowait()
            try:
                self.link.send(msg.encode(name, **fields), timeout_s=self.reply_timeout_s)
            except LinkLost as exc:
                raise self._lost_words(exc) from None
            except TimeoutError:
                raise RtError(f"{name}: the daemon does not take messages (window full for "
                              f"{self.reply_timeout_s:.0f} s)") from None
            deadline = time.monotonic() + self.reply_timeout_s
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    words = self.daemon.exited_words() if self.daemon else None
                    raise RtError(words or f"{name}: no answer from the daemon within "
                                           f"{self.reply_timeout_s:.1f} s")
                try:
                    m = self._replies.get(timeout=left)
                except queue.Empty:
                    continue
                if m is None:
                    raise self._lost_words(self._lost)
                if m.name == "error":
                    st = msg.STATUSES.get(m.fields["status"], m.fields["status"])
                    raise RtError(f"{name}: the daemon answered {st} (detail "
                                  f"{m.fields['detail']})")
                if m.name == want:
                    return m.fields

    def hello(self) -> dict:
        """The dictionary check; returns ``hello_reply``.

        Raises
        ------
        RtError
            When the daemon speaks another dictionary (version or CRC differ).
        """
        r = self.request("hello", dict_version=msg.DICT_VERSION,
                         dict_crc32=msg.dictionary_crc32())
        if r["dict_version"] != msg.DICT_VERSION or r["dict_crc32"] != msg.dictionary_crc32():
            raise RtError(f"the daemon speaks link dictionary {r['dict_version']} (CRC "
                          f"{r['dict_crc32']:08x}), this host {msg.DICT_VERSION} (CRC "
                          f"{msg.dictionary_crc32():08x}). Likely cause: the daemon and the "
                          f"piezoturn package come from different versions; install both from "
                          f"the same release.")
        return r

    def upload(self, blob: bytes, kind: str, upload_id: int | None = None) -> tuple[int, int]:
        """Upload a blob in chunks and commit it; returns ``(upload_id, crc32)``.

        The id defaults to one derived from the content, so a retry of the same blob reuses it
        (``already_committed`` then skips the chunks).

        Raises
        ------
        RtError
            Refused, incomplete, or the CRC the daemon computed differs from ours.
        """
        kinds = {v: k for k, v in msg.BLOB_KINDS.items()}
        if upload_id is None:
            upload_id = zlib.crc32(bytes([kinds[kind]]) + blob) or 1
        crc = msg.blob_crc32(blob)
        parts = msg.upload_messages(blob, upload_id=upload_id, blob_kind=kind)
        begin = msg.decode(parts[0]).fields
        r = self.request("upload_begin", **begin)
        status = msg.STATUSES[r["status"]]
        if status not in ("ok", "already_committed"):
            raise RtError(f"the daemon refused the {kind} upload ({len(blob)} bytes): {status}")
        if status == "ok":
            self.errors.clear()
            for raw in parts[1:-1]:
                try:
                    self.link.send(raw, timeout_s=self.reply_timeout_s)
                except (LinkLost, TimeoutError) as exc:
                    raise self._lost_words(exc) from None
        res = self.request("upload_commit", upload_id=upload_id)
        status = msg.STATUSES[res["status"]]
        if status != "ok":
            extra = f"; chunk errors: {self.errors}" if self.errors else ""
            raise RtError(f"the daemon did not apply the {kind} upload: {status} "
                          f"({res['chunks_received']} of {res['chunk_count']} chunks){extra}")
        if res["blob_crc32"] != crc:
            raise RtError(f"the daemon computed CRC {res['blob_crc32']:08x} for the {kind}, the "
                          f"host {crc:08x}: the upload is corrupt")
        return upload_id, crc

    def configure(self, *, silence_timeout_ms: int = DEFAULT_SILENCE_TIMEOUT_MS,
                  decimation: int = 10, config: tuple[int, int] | None = None) -> dict:
        """Set the link rules and activate a committed configuration.

        Parameters
        ----------
        silence_timeout_ms : int
            Host silence after which the daemon goes safe, ms.
        decimation : int
            Telemetry every N-th tick (1 = full rate, 0 = off).
        config : (upload_id, crc32), optional
            From :meth:`upload`; ``None`` keeps the active one (and clears a latched fault).

        Returns
        -------
        dict
            The ``configure_reply``.

        Raises
        ------
        RtError
            Refused, or the CRC echoed is not the one uploaded.
        """
        cid, crc = config if config is not None else (0, 0)
        r = self.request("configure", host_silence_timeout_ms=int(silence_timeout_ms),
                         telemetry_decimation=int(decimation), config_upload_id=cid,
                         config_crc32=crc)
        status = msg.STATUSES[r["status"]]
        if status != "ok":
            raise RtError(f"the daemon refused the configuration: {status}"
                          + (" (see its stderr with --verbose)" if status == "bad_value" else ""))
        if config is not None and r["config_crc32"] != crc:
            raise RtError(f"the daemon reports config CRC {r['config_crc32']:08x} active, "
                          f"expected {crc:08x}")
        return r

    def _command(self, name: str, **fields) -> dict:
        r = self.request(name, **fields)
        status = msg.STATUSES[r["status"]]
        if status != "ok":
            raise RtError(f"{name} refused by the daemon: {status} (daemon "
                          f"{describe_status(r)})")
        return r

    def arm(self, schedule: tuple[int, int]) -> dict:
        """Make a committed schedule ``(upload_id, crc32)`` the one to run."""
        return self._command("arm", schedule_upload_id=schedule[0], schedule_crc32=schedule[1])

    def start(self, schedule_crc32: int) -> dict:
        """Run the armed schedule."""
        return self._command("start", schedule_crc32=schedule_crc32)

    def abort(self, reason: str = "operator") -> dict:
        """Safe state now."""
        codes = {v: k for k, v in msg.ABORT_REASONS.items()}
        return self._command("abort", reason=codes[reason])

    def status(self) -> dict:
        """The daemon's ``status`` message."""
        return self.request("status_request")

    # ---- the control channel over the link ---------------------------------------------

    def _control_send(self, line: str, waiter: queue.Queue | None) -> int:
        text = line.encode("ascii", errors="replace")
        with self._request_lock:
            self._control_ref = (self._control_ref + 1) & 0xFFFF
            ref = self._control_ref
            if waiter is not None:
                self._control_waiting[ref] = waiter
        try:
            self.link.send(msg.encode("control", ref=ref, text=text),
                           timeout_s=self.reply_timeout_s)
        except LinkLost as exc:
            self._control_waiting.pop(ref, None)
            raise self._lost_words(exc) from None
        except TimeoutError:
            self._control_waiting.pop(ref, None)
            raise RtError(f"control {line!r}: the daemon does not take messages") from None
        return ref

    def _control_reply(self, fields: dict) -> None:
        waiter = self._control_waiting.pop(fields["ref"], None)
        if waiter is not None:
            waiter.put(fields)
        elif fields["status"] != 0:
            self.control_errors.append(fields["text"].decode("ascii", errors="replace"))

    def control(self, line: str) -> dict:
        """One command of the daemon's control channel, carried over the link (the backend's
        inputs: ``"sync 3"``, ``"speed_rpm 1280"``; ``"timing"``).  Works with a daemon this
        program did not start (``piezoturn run --rt PORT``).

        Returns
        -------
        dict
            The daemon's answer (as on its own control channel), with ``tick``: the loop's tick
            when the command was given; every tick from ``tick + 2`` on has seen it.

        Raises
        ------
        RtError
            The daemon refused the command (its words) or did not answer.
        """
        waiter: queue.Queue = queue.Queue()
        ref = self._control_send(line, waiter)
        deadline = time.monotonic() + self.reply_timeout_s
        while True:
            # in slices: a daemon that dies (or a link lost) while the host waits for its answer
            # is told at once, not after the whole timeout (the fail-safe relay waits here)
            try:
                r = waiter.get(timeout=min(0.01, max(deadline - time.monotonic(), 0.0)))
                break
            except queue.Empty:
                words = self.daemon.exited_words() if self.daemon else None
                if words or self._lost is not None or time.monotonic() >= deadline:
                    self._control_waiting.pop(ref, None)
                    raise RtError(words or self._lost_text() or
                                  f"control {line!r}: no answer from the daemon within "
                                  f"{self.reply_timeout_s:.1f} s") from None
        text = r["text"].decode("ascii", errors="replace")
        try:
            answer = json.loads(text)
        except json.JSONDecodeError:
            answer = {"event": "error", "error": text}
        if r["status"] != 0:
            raise RtError(f"the daemon refused the control command {line!r}: "
                          f"{answer.get('error', msg.STATUSES.get(r['status'], r['status']))}")
        answer["tick"] = r["tick"]
        return answer

    def control_nowait(self, line: str) -> None:
        """Send a control command without waiting for its answer (a spindle speed every few
        ms); a refusal is kept in :attr:`control_errors`."""
        self._control_send(line, None)

    def _lost_text(self) -> str | None:
        return None if self._lost is None else str(self._lost_words(self._lost))

    @property
    def lost(self) -> str | None:
        """Why the link to the daemon was lost, in words (None while it is up)."""
        return self._lost_text()

    def fault_words(self, fault: dict) -> str:
        """Plain words for a ``fault`` message."""
        name = msg.FAULTS.get(fault["fault"], str(fault["fault"]))
        words = f"fault {name} at tick {fault['tick']}: {_FAULT_WORDS.get(name, name)}"
        if name == "link_loss":
            words += f" ({fault['detail']} ms of silence)"
        return words + "; the actuator went to the safe state (hold, then retract)"

    def close(self, *, close_telemetry: bool = True) -> None:
        """Stop the heartbeats and the receiver, close the link and (unless told not to) the
        telemetry log."""
        self._stop.set()
        if self._hb is not None:
            self._hb.join(timeout=1.0)
        self.link.close()
        self._rx.join(timeout=1.0)
        if self.telemetry is not None and close_telemetry:
            self.telemetry.close()


def connect(port, *, daemon: DaemonProcess | None = None, telemetry: TelemetryLog | None = None,
            heartbeat: bool = True, timing: LinkTiming = LinkTiming(),
            connect_timeout_s: float = 3.0) -> RtClient:
    """Open the link (a port object or a URL such as ``/dev/ttyUSB0``), connect, say hello.

    Raises
    ------
    RtError
        With the plain-words cause of a failed connection.
    """
    try:
        link = Link.open(port, timing=timing) if isinstance(port, str) else \
            Link(port, timing=timing)
        link.connect(timeout_s=connect_timeout_s)
    except LinkLost as exc:
        words = daemon.exited_words() if daemon is not None else None
        raise RtError(f"cannot connect to the real-time daemon: {words or exc}") from None
    client = RtClient(link, daemon=daemon, telemetry=telemetry, heartbeat=heartbeat)
    try:
        client.hello()
    except RtError:
        client.close()
        raise
    return client


def measure_latency(rate_hz: float, duration_s: float, *, args=(),
                    executable: str | None = None) -> dict:
    """Run the daemon without a link for ``duration_s`` and return its latency report.

    Parameters
    ----------
    rate_hz : float
        Tick rate, Hz.
    duration_s : float
        Run time, s.
    args : sequence of str
        Further daemon options (``--cpu 1``, ``--priority 0``).
    executable : str, optional
        Default :func:`find_daemon`.

    Returns
    -------
    dict
        ``ticks``, ``overruns``, ``missed_ticks``, ``min_us``, ``mean_us``, ``p50_us``,
        ``p99_us``, ``p999_us``, ``max_us``, ``max_work_us``, ``mode``, ``sched_fifo``, ``mlock``,
        ``histogram_us`` (pairs of 1-us bin and count; the last bin, 1000, collects the rest).
    """
    exe = executable or find_daemon()
    cmd = [exe, "--port", "none", "--control", "none", "--rate-hz", f"{rate_hz:g}",
           "--duration-s", f"{duration_s:g}", *args]
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=duration_s + 60.0)
    except subprocess.TimeoutExpired:
        raise RtError(f"the daemon did not finish its {duration_s:g} s latency run") from None
    if out.returncode != 0:
        raise RtError(f"the daemon piezoturn-rtd exited with status {out.returncode}: "
                      f"{out.stderr.strip()}")
    for line in out.stdout.splitlines():
        ev = json.loads(line)
        if ev.get("event") == "exit":
            ev["warnings"] = [w for w in out.stderr.splitlines() if "WARNING" in w]
            return ev
    raise RtError("the daemon printed no latency report")


def machine_description() -> str:
    """The machine a measurement ran on: host name, CPU model and count, kernel.

    Examples
    --------
    >>> "CPU" in machine_description()
    True
    """
    import platform
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    preempt = ""
    try:
        with open("/sys/kernel/realtime", encoding="ascii") as f:
            preempt = " PREEMPT_RT" if f.read().strip() == "1" else ""
    except OSError:
        pass
    return (f"{platform.node()}: {os.cpu_count()} CPU {model}, {platform.system()} "
            f"{platform.release()}{preempt}")


def latency_line(report: dict) -> str:
    """The cyclictest-style summary of a latency report.

    Examples
    --------
    >>> latency_line({"rate_hz": 5000, "ticks": 10, "overruns": 0, "missed_ticks": 0,
    ...               "p99_us": 12, "max_us": 20.5, "mean_us": 8.0, "mode": "realtime"})
    '5000 Hz: ticks=10 overruns=0 missed=0 mean_us=8.0 p99_us=12 max_us=20.5 (realtime)'
    """
    r = report
    return (f"{r['rate_hz']:g} Hz: ticks={r['ticks']} overruns={r['overruns']} "
            f"missed={r['missed_ticks']} mean_us={r['mean_us']:.1f} p99_us={r['p99_us']:g} "
            f"max_us={r['max_us']:.1f} ({r['mode']})")
