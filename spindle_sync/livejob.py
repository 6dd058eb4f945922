"""A live run: the program on the real-time daemon and a CNC, progress, a run log, and the same
report as a dry run from that log.

:func:`run_live` takes a :class:`~spindle_sync.prepare.Prepared` program (checked, expanded,
scheduled) and

1. configures the daemon ``piezoturn-rtd`` (spawned on a pty, or at a given port) with the
   controller of the dry run (same law, same plant for the sim backend, the repetitive
   feedforward learning only while a profile is on, as the dry run does), uploads the
   PhaseSchedule, arms and starts it (its ops then wait for the CNC's sync points);
2. starts the mock CNC in its own process on a pty (:class:`spindle_sync.dnc.CncProcess`), or
   opens the DNC line of a real one (a serial port or ``socket://``), and drip-feeds it the
   expanded CNC program over the DNC line protocol (XON/XOFF, :mod:`spindle_sync.dnc`);
3. relays in real time: the CNC's sync points and spindle speed to the daemon over the link
   (its control channel, message ``control``: the sim backend's spindle and encoder follow the
   CNC's), the daemon's *done* back to the CNC (``$DONE k``, the M66 / M159 handshake);
4. fails safe: a daemon fault, the daemon's exit, a lost or silent link, a CNC alarm, a closed
   DNC line, the time limit or Ctrl-C -- the CNC hears it (the machine's abort sequence, feed
   hold and alarm) and the actuator goes to the safe state (the daemon retracts it);
5. shows progress on stderr (source line, percentage, ETA, sync point, spindle speed, tracking
   error) and writes everything to the run log (:mod:`spindle_sync.runlog`: events in JSON
   lines, telemetry and CNC reports in compact binary records, both crash-safe).

:func:`result_from_log` rebuilds a :class:`~spindle_sync.dryrun.DryRunResult` from such a log
(the daemon's tool positions and spindle phase, the CNC's axes), so that
:func:`spindle_sync.metrics.compute_metrics` and :func:`spindle_sync.report.write_report` give
the same report as for a dry run (``piezoturn report LOG``).
"""

from __future__ import annotations

import math
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

__all__ = ["LiveOptions", "LiveResult", "LiveLog", "run_live",
           "read_log", "LogData", "result_from_log", "live_section", "report_from_log",
           "LiveError"]


class LiveError(RuntimeError):
    """A live run could not be set up or its log cannot be read, in plain words."""


@dataclass(frozen=True)
class LiveOptions:
    """How to run live.

    Attributes
    ----------
    rt : str
        ``"spawn"``: start ``piezoturn-rtd`` (sim backend) on a pty; else the port of a running
        daemon (a device path or ``socket://host:port``).
    cnc : str
        ``"mock"``: the mock CNC in its own process on a pty; else the DNC line of a CNC
        speaking the DNC line protocol (a serial device, a pty path, ``socket://host:port``).
    decimation : int
        Telemetry every N-th tick (1: every tick, what the report needs best).
    silence_timeout_ms : int or None
        Host silence after which the daemon goes safe, ms.  None: 500 for a daemon at a port
        (``rt`` a port: it may drive a machine), 2000 for the spawned sim daemon (an ordinary
        computer under load may keep this host from running for a few hundred ms, and a
        simulated plant cannot be hurt by it).
    cnc_host_timeout_s : float
        The mock CNC's host watchdog: it feed-holds when nothing came from this host for this
        long while the program runs, s.
    seed : int
        Noise seed of the simulated plant (sim backend).
    repetitive : bool
        Load the repetitive feedforward for programs with a profile (as the dry run).
    stall_fault_us : int or None
        Daemon ``--stall-fault-us`` (None: the backend's default; the sim backend's simulated
        clock never faults on a stall).
    chunk_ticks : int
        The mock CNC's step, ticks (25 = 5 ms: a PLC scan).
    max_time_s : float
        Give up after this much wall time, s.
    cnc_ready_timeout_s : float
        Longest wait for the CNC to announce itself (``@READY``), s.
    rt_silence_ms : int
        With telemetry on: no telemetry from the daemon for this long while the program runs is
        a lost daemon (the CNC is stopped then, before the link's own 3 s timeout), ms.  A dead
        daemon or a pulled line that closes the port is noticed at once, without it.
    material : MaterialConfig or None
        Cutting coefficients of the force the sim backend's workpiece puts on its plant (the
        dry run's ``material``); None: the part is cut without force.
    edge_chip_um : float
        Chip over which the edge forces build up, um (the dry run's).
    """
    rt: str = "spawn"
    cnc: str = "mock"
    decimation: int = 1
    silence_timeout_ms: int | None = None
    seed: int = 1
    repetitive: bool = True
    stall_fault_us: int | None = None
    chunk_ticks: int = 25
    max_time_s: float = 600.0
    cnc_ready_timeout_s: float = 10.0
    rt_silence_ms: int = 1000
    cnc_host_timeout_s: float = 2.0
    material: object = None
    edge_chip_um: float = 2.0

    @property
    def host_silence_timeout_ms(self) -> int:
        """The daemon's host-silence timeout this run uses, ms."""
        if self.silence_timeout_ms is not None:
            return int(self.silence_timeout_ms)
        return 2000 if self.rt == "spawn" else 500


@dataclass
class LiveResult:
    """How a live run ended.

    Attributes
    ----------
    finished : bool
        The CNC ran the program to its end and the daemon reported no fault.
    alarm : str or None
        The CNC's alarm.
    fault : str or None
        The daemon's fault, in words (the tool went to the safe state).
    problems : list of str
        Anything else that went wrong (link lost, a process exited), in words.
    log_path : str
    final : dict
        The daemon's last word on the tool (``safe_state`` 3 = retracted), when it was spawned.
    interrupted : bool
        Stopped by Ctrl-C.
    """
    finished: bool
    alarm: str | None
    fault: str | None
    problems: list
    log_path: str
    final: dict = field(default_factory=dict)
    interrupted: bool = False

    @property
    def ok(self) -> bool:
        """Completed without an alarm, a fault or a problem."""
        return self.finished and self.alarm is None and self.fault is None and not self.problems


class LiveLog:
    """The run log of a live run, and what the relay needs to know from telemetry.

    Wraps :class:`spindle_sync.runlog.TelemetryLog` (same files) and keeps the latest record,
    when telemetry last arrived, and the actuator's *done* index: after sync point ``k`` was
    given to the daemon at tick ``T`` (the control answer's tick + 2), a record of tick
    ``>= T`` with its done flag set means "done through ``k``", without it "done through
    ``k - 1``".

    Parameters
    ----------
    path : str
        The events file (the binary telemetry file goes beside it).
    header : dict
    """

    def __init__(self, path: str, header: dict):
        from spindle_sync.runlog import TelemetryLog
        self._log = TelemetryLog(path, header=header)
        self._lock = threading.Lock()
        self.path = path
        self.last_record = None
        self.last_arrival_s: float | None = None
        self.records = 0
        self._sync = 0
        self._sync_tick = 0
        self._done = 0

    # the RtClient calls add() from its receive thread
    def add(self, fields: dict) -> None:
        """Log one telemetry message (RtClient's callback)."""
        self._log.add(fields)
        recs = fields["records"]
        if not recs:
            return
        with self._lock:
            self.last_arrival_s = time.monotonic()
            self.records += len(recs)
            last = recs[-1]
            if self.last_record is None or last[0] >= self.last_record[0]:
                self.last_record = last
            done_bit = _telemetry_done_bit()
            for r in recs:
                if r.tick >= self._sync_tick:
                    self._done = self._sync if r.flags & done_bit else max(self._sync - 1, 0)

    def add_cnc(self, fields: dict) -> None:
        """Log one CNC status report (``@P``)."""
        self._log.add_cnc(fields)

    def event(self, kind: str, **fields) -> None:
        """Log an event line."""
        self._log.event(kind, **fields)

    def sync_given(self, index: int, tick: int) -> None:
        """Sync point ``index`` reached the daemon; ticks from ``tick`` on have seen it."""
        with self._lock:
            self._sync, self._sync_tick = int(index), int(tick)
            self._done = min(self._done, max(int(index) - 1, 0))
        self.event("sync", index=int(index), tick=int(tick), host_time_s=time.monotonic())

    @property
    def done_index(self) -> int:
        """Highest sync point whose operation (and all before it) the daemon completed."""
        with self._lock:
            return self._done

    @property
    def overflow(self) -> int:
        return self._log.overflow

    @property
    def lost_on_line(self) -> int:
        return self._log.lost_on_line

    @property
    def bytes_written(self) -> tuple[int, int]:
        """Bytes of the events file and of the telemetry file so far."""
        return self._log.bytes_written

    def close(self) -> None:
        """Flush and close both files."""
        self._log.close()


def _config_blob(prepared, options: LiveOptions, workpiece) -> bytes:
    """The daemon's configuration: the prepared program's loop set-up, as the dry run loads it,
    and the blank the sim backend cuts (with the dry run's force)."""
    from actuator_rt.nonlinear_plant import NonlinearPlant
    from spindle_sync.rtclient import config_blob_from_setup
    return config_blob_from_setup(prepared.setup,
                                  plant=NonlinearPlant(prepared.actuator, seed=options.seed),
                                  repetitive=options.repetitive,
                                  surface=workpiece.surface(options.material,
                                                            options.edge_chip_um))


class _ToolRelay:
    """The CNC's tool for the sim backend's workpiece: each ``@P`` report becomes ``tool X Z
    SPAN FEED`` (the backend moves the tool there over the CNC time since the report before),
    with X where the dry run's cut has it (:class:`~spindle_sync.workpiece.ToolApproach`: away
    until the program has brought it to the work) and the longitudinal feed by the dry run's
    rule (:func:`spindle_sync.dryrun.longitudinal_feed_mm_per_rev`)."""

    def __init__(self, workpiece):
        from spindle_sync.workpiece import ToolApproach
        self.approach = ToolApproach(workpiece)
        self._prev = None               # (t_s, x_mm, z_mm) of the report before

    def command(self, f: dict) -> str:
        from spindle_sync.dryrun import longitudinal_feed_mm_per_rev
        t, x, z = float(f["t_s"]), float(f["x_mm"]), float(f["z_mm"])
        x_cut = float(self.approach.x_mm(_OneReport(x, f["state"], f["line"]))[0])
        span, feed = 0.0, 0.0
        if self._prev is not None and t > self._prev[0]:
            span = t - self._prev[0]
            dx, dz = x - self._prev[1], z - self._prev[2]
            feed = float(longitudinal_feed_mm_per_rev(dx, dz, math.hypot(dx, dz) / span,
                                                      f["rpm"]))
        self._prev = (t, x, z)
        return f"tool {x_cut:.6f} {z:.6f} {span:.6f} {feed:.6f}"


class _OneReport:
    """One ``@P`` report as the one-tick trace :meth:`ToolApproach.x_mm` reads."""

    def __init__(self, x_mm: float, state: int, line: int):
        self.x_mm = np.array([x_mm])
        self.state = np.array([state], dtype=np.int8)
        self.line = np.array([line], dtype=np.int32)

    def __len__(self) -> int:
        return 1


class _Cnc:
    """The CNC end of the run: the mock CNC process on a pty, or the DNC line of a CNC."""

    def __init__(self, opt: LiveOptions, machine_name: str, machine, dt: float, text: str):
        from spindle_sync.dnc import (CncProcess, DncSender, FdLine, HostWatch, abort_bytes,
                                      open_line)
        self.proc = None
        self.port = None
        self.dnc = machine.dnc
        if opt.cnc == "mock":
            self.proc = CncProcess(machine_name, dt_s=dt, chunk_ticks=opt.chunk_ticks,
                                   host_timeout_s=opt.cnc_host_timeout_s)
            line = FdLine(self.proc.fd, "the mock CNC's DNC line")
            self.name = "the mock CNC"
        else:
            line = self.port = open_line(opt.cnc, baud=machine.dnc.baud)
            self.name = f"the CNC on {opt.cnc}"
        self.sender = DncSender(line, text, baud=machine.dnc.baud,
                                keepalive_s=machine.dnc.keepalive_ms / 1e3)
        fd = line.fileno()
        # should this process be killed, the CNC still hears it at once
        self.watch = HostWatch(fd, abort_bytes(self.dnc.abort_line, self.dnc.abort_byte,
                                               "the piezoturn host process died")) \
            if fd is not None else None

    def abort(self, reason: str) -> bool:
        """The machine's abort sequence (feed hold + alarm); False when the line is gone."""
        from spindle_sync.dnc import DncError
        try:
            self.sender.abort(reason, line=self.dnc.abort_line, byte=self.dnc.abort_byte)
            return True
        except DncError:
            return False

    def exited_words(self) -> str | None:
        return self.proc.exited_words() if self.proc is not None else None

    def close(self) -> None:
        if self.watch is not None:
            self.watch.stop()
        if self.proc is not None:
            self.proc.stop()
        if self.port is not None:
            self.port.close()


class _SilenceWhileAwake:
    """How long a source has been silent, counting only the time this host ran.

    A host kept from running (an ordinary computer under load) finds what arrived meanwhile
    still unread in its buffer: the time it slept is no silence of the source.

    Parameters
    ----------
    now_s : float
        The host's clock (``time.monotonic()``) at the start, s.
    gap_s : float
        A call this much later than the one before means the host did not run between them
        (the relay calls every few ms), s.

    Examples
    --------
    >>> w = _SilenceWhileAwake(0.0)
    >>> [round(w.silent_s(t / 1000, 0.0), 3) for t in range(0, 1201, 2)][-1]
    1.2
    >>> w.silent_s(4.2, 0.0)        # the host slept 3 s: none of it counts
    0.0
    >>> w.silent_s(4.21, None) is None
    True
    """

    def __init__(self, now_s: float, gap_s: float = 0.05):
        self.gap_s = float(gap_s)
        self._last_call_s = self._awake_since_s = float(now_s)

    def silent_s(self, now_s: float, last_arrival_s: float | None) -> float | None:
        """Silence at ``now_s`` since ``last_arrival_s`` (None: nothing yet), s."""
        if now_s - self._last_call_s > self.gap_s:
            self._awake_since_s = now_s
        self._last_call_s = now_s
        if last_arrival_s is None:
            return None
        return now_s - max(last_arrival_s, self._awake_since_s)


class _Relay:
    """The live loop between the CNC and the daemon (see the module docstring, 3 and 4)."""

    def __init__(self, opt, log, client, dp, progress, on_cnc_event):
        self.opt, self.log, self.client, self.dp = opt, log, client, dp
        self.cnc: _Cnc | None = None
        self.progress = progress
        self.on_cnc_event = on_cnc_event
        self.alarm: str | None = None
        self.fault_words: str | None = None
        self.finished = False
        self.problems: list[str] = []
        self.cnc_alarmed = False        # the CNC reported its alarm (@A)
        self.started = False
        self.ended = False
        self.relay_sync = self.relay_speed = True
        self.relay_tool: _ToolRelay | None = None    # set when the backend takes `tool`
        self._last_rpm = None
        self._done_sent = 0
        self._n_faults = 0
        self._cnc_aborted = self._failed_safe = False
        self._telemetry_silence = _SilenceWhileAwake(time.monotonic())
        self.state = {"line": 0, "sync": 0, "rpm": 0.0, "t_s": 0.0}

    def problem(self, words: str) -> None:
        self.problems.append(words)
        self.log.event("problem", words=words, host_time_s=time.monotonic())
        self.ended = True

    def on_status(self, ev, now: float) -> None:
        from spindle_sync.rtclient import RtError
        f = ev.fields
        if ev.kind == "READY" and not self.started:
            self.cnc.sender.command("$START")
            self.started = True
            self.log.event("cnc_start", dialect=f["dialect"], host_time_s=now)
        elif ev.kind == "P":
            self.state.update(line=f["line"], sync=f["sync"], rpm=f["rpm"], t_s=f["t_s"])
            self.log.add_cnc(f)
            self.progress.clock.update(cnc_line=f["line"] + self.cnc.sender.leading_tape_lines,
                                       cnc_time_s=f["t_s"])
            if self.relay_speed and (self._last_rpm is None
                                     or abs(f["rpm"] - self._last_rpm) > 0.05):
                self.client.control_nowait(f"speed_rpm {f['rpm']:.4f}")
                self._last_rpm = f["rpm"]
            if self.relay_tool is not None:
                self.client.control_nowait(self.relay_tool.command(f))
        elif ev.kind == "S":
            # a backend that reads the CNC's sync points itself has it by now: the records
            # from the next one on reflect it
            rec = self.log.last_record
            tick = 0 if rec is None else int(rec[0]) + 1
            if self.relay_sync:
                try:
                    tick = int(self.client.control(f"sync {f['index']}")["tick"]) + 2
                except RtError as exc:
                    self.problem(f"the daemon did not take sync point {f['index']}: {exc}")
            self.log.sync_given(f["index"], tick)
        elif ev.kind == "B":
            self.log.event("block", **f)
        elif ev.kind == "A":
            self.alarm = f"{f['code']}: {f['message']}"
            self.cnc_alarmed = True
            self.log.event("alarm", **f, host_time_s=now)
            self.ended = True
        elif ev.kind == "E":
            self.finished = True
            self.log.event("end", **f)
            self.ended = True
        if self.on_cnc_event is not None:
            self.on_cnc_event(ev, self.dp, self.client)

    def relay_faults(self) -> None:
        from spindle_sync.link import messages as msg
        d = self.log.done_index
        if d != self._done_sent:
            self.cnc.sender.command(f"$DONE {d}")
            self._done_sent = d
        if len(self.client.faults) > self._n_faults:
            fl = self.client.faults[self._n_faults]
            self._n_faults = len(self.client.faults)
            name = msg.FAULTS.get(fl["fault"], str(fl["fault"]))
            if self.fault_words is None:
                self.fault_words = self.client.fault_words(fl)
            self.log.event("fault", name=name, tick=fl["tick"], detail=fl["detail"],
                           words=self.client.fault_words(fl), host_time_s=time.monotonic())
            if not self.cnc_alarmed:
                self.abort_cnc(f"actuator {name}")

    def abort_cnc(self, reason: str) -> None:
        """Tell the CNC: feed hold and alarm (once)."""
        if self._cnc_aborted:
            return
        self._cnc_aborted = True
        sent = self.cnc.abort(reason)
        self.log.event("cnc_abort", reason=reason, sent=sent, host_time_s=time.monotonic())

    def daemon_lost(self, now: float) -> str | None:
        """The daemon or its link is gone: in words, else None."""
        if self.dp is not None and self.dp.exited_words():
            return self.dp.exited_words()
        if self.client.lost:
            return self.client.lost
        silent_s = self._telemetry_silence.silent_s(now, self.log.last_arrival_s)
        if (self.opt.decimation > 0 and self.opt.rt_silence_ms > 0 and silent_s is not None
                and silent_s > self.opt.rt_silence_ms / 1e3):
            return (f"no telemetry from the real-time daemon for {1e3 * silent_s:.0f} ms "
                    f"(the link or the daemon stalled)")
        return None

    def step(self, now: float) -> None:
        from spindle_sync.dnc import DncError
        try:
            for ev in self.cnc.sender.poll(now):
                self.on_status(ev, now)
            self.relay_faults()
        except DncError as exc:
            self.problem(f"{exc} (it can no longer be told to stop)")
            return
        lost = self.daemon_lost(now)
        if lost is not None:
            self.problem(lost)
            return
        words = self.cnc.exited_words()
        if words is not None and not self.ended:
            self.problem(words or f"{self.cnc.name} stopped")
            return
        rec = self.log.last_record
        self.progress.show(sync=self.state["sync"], rpm=self.state["rpm"],
                           tracking_um=None if rec is None else rec[2] - rec[3])

    def run(self) -> None:
        t0 = time.monotonic()
        while not self.ended:
            now = time.monotonic()
            if now - t0 > self.opt.max_time_s:
                self.problem(f"the run took longer than {self.opt.max_time_s:g} s: stopped")
                break
            if (self.cnc.sender.ready is None
                    and now - t0 > self.opt.cnc_ready_timeout_s):
                self.problem(f"{self.cnc.name} did not announce itself (@READY) within "
                             f"{self.opt.cnc_ready_timeout_s:g} s: is it a CNC speaking the "
                             f"piezoturn DNC protocol, at {self.cnc.dnc.baud} baud?")
                break
            self.step(now)
            self.cnc.sender.wait(0.002)     # the CNC reports every 5 ms: wake up for it

    def fail_safe(self) -> None:
        """After anything but a clean end: the CNC stopped, the actuator safe (once)."""
        if self._failed_safe or self.cnc is None:
            return
        self._failed_safe = True
        reason = self.fault_words or (self.problems[0] if self.problems else self.alarm)
        tell_cnc = not self.cnc_alarmed and self.started
        if tell_cnc:
            self.abort_cnc(f"{reason}")
        daemon_alive = self.dp is None or not self.dp.exited_words()
        if daemon_alive and self.client.lost is None and self.fault_words is None:
            from spindle_sync.rtclient import RtError
            try:
                self.client.abort("host_error")     # the actuator must not stay in the cut
            except RtError as exc:
                self.problems.append(f"could not abort the daemon: {exc}")
        if tell_cnc:
            self._await_cnc_alarm(0.5)

    def _await_cnc_alarm(self, timeout_s: float) -> None:
        from spindle_sync.dnc import DncError
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and not self.cnc_alarmed:
            try:
                for ev in self.cnc.sender.poll():
                    if ev.kind == "A":
                        self.on_status(ev, time.monotonic())
            except DncError:
                return
            time.sleep(0.002)


def _start_daemon(opt: LiveOptions, log: LiveLog, rate_hz: float):
    """Spawn or connect the daemon, configure it, upload, arm and start the schedule."""
    from spindle_sync import rtclient as rc
    dp = None
    args = [] if opt.stall_fault_us is None else ["--stall-fault-us", str(opt.stall_fault_us)]
    if opt.rt == "spawn":
        dp = rc.DaemonProcess(rate_hz=rate_hz, args=args)
        log.event("daemon", ready=dp.ready)
    try:
        client = rc.connect(dp.port if dp is not None else opt.rt, daemon=dp, telemetry=log)
    except rc.RtError:
        if dp is not None:
            dp.kill()
        raise
    return dp, client


def _arm_and_start(prepared, opt: LiveOptions, log: LiveLog, client, relay: _Relay,
                   workpiece) -> None:
    from spindle_sync.rtclient import RtError
    cfg = client.upload(_config_blob(prepared, opt, workpiece), "config")
    client.configure(silence_timeout_ms=opt.host_silence_timeout_ms,
                     decimation=opt.decimation, config=cfg)
    # a daemon that ran before keeps the last sync index and speed: start from 0; a backend
    # that reads the CNC's sync points or spindle itself refuses them, and is not relayed to
    for word, attr in (("sync", "relay_sync"), ("speed_rpm", "relay_speed")):
        try:
            client.control(f"{word} 0")
        except RtError as exc:
            setattr(relay, attr, False)
            log.event("not_relayed", input=word, words=str(exc))
    # the CNC's tool for a backend that cuts the part itself (sim): none until the first report
    try:
        client.control("tool away")
        relay.relay_tool = _ToolRelay(workpiece)
    except RtError as exc:
        log.event("not_relayed", input="tool", words=str(exc))
    sched = client.upload(prepared.schedule.schedule.to_bytes(), "schedule")
    client.arm(sched)
    client.start(sched[1])
    log.event("started", config_crc32=cfg[1], schedule_crc32=sched[1],
              host_time_s=time.monotonic())


def _wind_down(relay: _Relay, client, log: LiveLog) -> None:
    """The daemon finishes the ops the CNC no longer waits for (the last retract); its state
    and timing go into the log."""
    from spindle_sync.link import messages as msg
    from spindle_sync.rtclient import RtError
    if client.lost is not None or (relay.dp is not None and relay.dp.exited_words()):
        return
    try:
        if relay.finished and relay.fault_words is None:
            end = time.monotonic() + 2.0
            while time.monotonic() < end and msg.STATES[client.status()["state"]] not in (
                    "done", "safe"):
                time.sleep(0.02)
        time.sleep(0.05)                   # the last telemetry
        st = client.status()
        log.event("daemon_status", **st)
        if st["fault"] and relay.fault_words is None:
            relay.fault_words = f"fault {msg.FAULTS.get(st['fault'], st['fault'])}"
        log.event("daemon_timing", **client.control("timing"))
    except RtError as exc:
        relay.problems.append(str(exc))


def run_live(prepared, program_text: str, log_path: str, options: LiveOptions | None = None, *,
             header: dict | None = None, stream=None, show_progress: bool = True,
             machine_name: str = "linuxcnc-sim-lathe",
             on_cnc_event: Callable | None = None) -> LiveResult:
    """Run a prepared program live; see the module docstring.

    Parameters
    ----------
    prepared : spindle_sync.prepare.Prepared
        Must be ``ok``.
    program_text : str
        The extended source program (kept in the log, so the report can re-prepare it).
    log_path : str
        The run log's events file (the telemetry file goes beside it).
    options : LiveOptions, optional
    header : dict, optional
        Extra header fields (the config names the report re-loads).
    stream : file, optional
        Where progress goes (default stderr).
    show_progress : bool
    machine_name : str
        Machine config name or path for the mock CNC process.
    on_cnc_event : callable, optional
        ``on_cnc_event(status, daemon, client)`` after each CNC status line is handled (tests
        inject faults at a sync point).

    Returns
    -------
    LiveResult

    Raises
    ------
    spindle_sync.rtclient.RtError
        The daemon could not be started, connected or configured, or the CNC's line not
        opened (nothing has moved).
    """
    from spindle_sync import rtclient as rc
    from spindle_sync.dnc import DncError
    from spindle_sync.live_progress import LiveProgress, ProgramClock
    if not prepared.ok:
        raise ValueError("the program has errors or an infeasible job: see its diagnostics")
    opt = options or LiveOptions()
    dt = float(prepared.actuator.plant.dt_s)
    exp = prepared.expansion
    from spindle_sync.workpiece import infer_workpiece
    head = {"program": program_text, "filename": prepared.filename,
            "workpiece": infer_workpiece(exp.check.moves).as_dict(), "law": prepared.law, "dt_s": dt,
            "options": {"decimation": opt.decimation, "seed": opt.seed,
                        "repetitive": opt.repetitive, "rt": opt.rt, "cnc": opt.cnc,
                        "force": opt.material is not None},
            "started": time.time(), **(header or {})}
    log = LiveLog(log_path, head)
    progress = LiveProgress(ProgramClock.for_expansion(exp, program_text), stream or sys.stderr,
                            enabled=show_progress)
    dp = client = relay = cnc = None
    final: dict = {}
    interrupted = False
    try:
        try:
            # the CNC's line first: a wrong port is found before anything is set up
            cnc = _Cnc(opt, machine_name, prepared.machine, dt, exp.program_text)
            dp, client = _start_daemon(opt, log, 1.0 / dt)
            relay = _Relay(opt, log, client, dp, progress, on_cnc_event)
            from spindle_sync.workpiece import Workpiece
            _arm_and_start(prepared, opt, log, client, relay, Workpiece(**head["workpiece"]))
            relay.cnc = cnc
        except (rc.RtError, DncError) as exc:
            # the CNC never started: nothing has moved; a daemon left armed is stood down
            if client is not None and client.lost is None:
                try:
                    client.abort("host_error")
                except rc.RtError:
                    pass
            if cnc is not None:
                cnc.close()
            log.event("stop", finished=False, alarm=None, fault=None, problems=[str(exc)],
                      host_time_s=time.monotonic())
            relay = None
            raise rc.RtError(str(exc)) from None
        try:
            relay.run()
        except KeyboardInterrupt as exc:
            interrupted = True
            relay.problem(str(exc) or "interrupted by the operator (Ctrl-C)")
        except (rc.RtError, DncError) as exc:
            relay.problem(str(exc))
        if not relay.finished or relay.fault_words or relay.problems:
            relay.fail_safe()
        _wind_down(relay, client, log)
    except BaseException:
        if relay is not None:
            relay.fail_safe()        # whatever broke here, the CNC and the actuator stop
        raise
    finally:
        progress.close()
        _close_all(log, client, dp, relay, final)
    return LiveResult(relay.finished and relay.fault_words is None and not relay.problems,
                      relay.alarm, relay.fault_words, relay.problems, log_path, final,
                      interrupted)


def _close_all(log: LiveLog, client, dp, relay: _Relay | None, final: dict) -> None:
    """Stop the CNC, the link and the daemon (which exits only in the safe state); the stop
    event last (when the run got going), then the log is closed."""
    from spindle_sync import rtclient as rc
    problems = relay.problems if relay is not None else []
    if relay is not None and relay.cnc is not None:
        relay.cnc.close()
    if client is not None:
        client.close(close_telemetry=False)
    if dp is not None:
        try:
            exit_report = dp.stop()
            final.update(exit_report.get("final", {}))
            log.event("daemon_exit", **exit_report)
        except rc.RtError as exc:
            problems.append(str(exc))
    if relay is not None and relay.cnc is not None:
        log.event("stop", finished=relay.finished, alarm=relay.alarm, fault=relay.fault_words,
                  problems=problems, overflow=log.overflow, lost_on_line=log.lost_on_line,
                  host_time_s=time.monotonic())
    log.close()


# =============================================================================== the log
@dataclass
class LogData:
    """A live run's log, parsed.

    Attributes
    ----------
    header : dict
    ticks : numpy.ndarray of int64
        Daemon ticks with a record (sorted, unique).
    records : numpy.ndarray
        ``(n, 7)``: tick, phase_rev, setpoint_um, position_um, command_v, fault, flags.
    host_time_s : numpy.ndarray
        Per record: when the host received it (its message), s (monotonic).
    cnc : numpy.ndarray
        The CNC's ``@P`` reports (structured: ``t_s``, ``wall_s``, ``x_mm``, ``z_mm``,
        ``rpm``, ``command_rpm``, ``state``, ``line``, ``sync``), in arrival order.
    syncs : list of dict
        Sync points given to the daemon (``index``, ``tick``).
    events : list of dict
        Every other event line (``started``, ``alarm``, ``end``, ``fault``, ``stop``, ...).
    partial_bytes : int
        Bytes of a telemetry record cut short at the end of the file (a killed writer).
    op_index : numpy.ndarray
        Per record: the daemon player's current op (the ops it completed) -- when each op
        really started, for comparing with what the program asks for.
    """
    header: dict
    ticks: np.ndarray
    records: np.ndarray
    host_time_s: np.ndarray
    cnc: np.ndarray
    syncs: list
    events: list
    partial_bytes: int = 0
    op_index: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    def event(self, kind: str) -> dict | None:
        """The last event of that kind, or None."""
        for e in reversed(self.events):
            if e.get("kind") == kind:
                return e
        return None


_RECORD_COLUMNS = ("tick", "phase_rev", "setpoint_um", "position_um", "command_v", "fault",
                   "flags")
_COL = {name: k for k, name in enumerate(_RECORD_COLUMNS)}   # LogData.records' columns


def _telemetry_done_bit() -> int:
    from actuator_rt.rt import TELEMETRY_DONE
    return TELEMETRY_DONE


def read_log(path) -> LogData:
    """Parse a live run's log (the events file; its telemetry file beside it).

    A log cut short (a killed host) reads up to its last whole record and event.

    Raises
    ------
    LiveError
        Not a log of a live run (no header, no telemetry), or unreadable.
    """
    from spindle_sync.runlog import RunLogError, read_run_log
    try:
        run = read_run_log(path)
    except RunLogError as exc:
        raise LiveError(str(exc)) from None
    tele = run.telemetry
    if tele.size == 0:
        raise LiveError(f"{path}: no telemetry in the log (the run never started)")
    # the first copy of a record (datagrams may come twice); arrival: its message's
    ticks, first = np.unique(tele["tick"].astype(np.int64), return_index=True)
    recs = np.column_stack([tele[c][first].astype(float) for c in _RECORD_COLUMNS])
    syncs = [e for e in run.events if e.get("kind") == "sync"]
    events = [e for e in run.events if e.get("kind") != "sync"]
    # the header names the fields: a file without op_index (written before it) still reads
    ops = (tele["op_index"][first].astype(np.int64) if "op_index" in tele.dtype.names
           else np.zeros(ticks.size, dtype=np.int64))
    return LogData(run.header, ticks, recs, tele["host_time_s"][first].astype(float), run.cnc,
                   syncs, events, run.partial_bytes, ops)


def _prepare_from_header(header: dict):
    from actuator_rt.actuator_config import ActuatorConfig, ControllerConfig
    from gcode_ext.machine import MachineConfig
    from spindle_sync.config import load_config
    from spindle_sync.prepare import prepare
    machine = load_config("machines", header.get("machine", "linuxcnc-sim-lathe"), MachineConfig)
    actuator = load_config("actuators", header.get("actuator", "lathe"), ActuatorConfig)
    controller = load_config("controllers", header.get("controller", "lathe"), ControllerConfig)
    prepared = prepare(header["program"], filename=header.get("filename", "<program>"),
                       machine=machine, actuator=actuator, controller=controller,
                       law=header.get("law", "rst+zpetc"))
    if not prepared.ok:
        raise LiveError("the program in the log no longer schedules with these configs: "
                        + "; ".join(d.format() for d in prepared.diagnostics.items[:3]))
    return prepared


def _host_wall(ticks: np.ndarray, host_s: np.ndarray, dt: float) -> np.ndarray:
    """Wall time of every tick: each record no later than it arrived, the daemon's ticks
    dt apart while it keeps up (the lower envelope of arrival minus the ticks since)."""
    ok = np.isfinite(host_s)
    if not ok.any():
        return ticks * dt
    t = np.interp(ticks, ticks[ok], host_s[ok])
    # lower envelope from the end: a record can not have been made after a later one arrived
    # minus the ticks between them
    base = t - ticks * dt
    base = np.minimum.accumulate(base[::-1])[::-1]
    return base + ticks * dt


def result_from_log(path, *, prepared=None, data: LogData | None = None):
    """Rebuild a dry-run result from a live run's log, for ``compute_metrics`` / ``write_report``.

    The daemon's telemetry gives, per tick, the tool position (the sim backend's plant), the
    set-point, the command and the spindle phase from its encoder (phase 0 = index); the CNC's
    reports give X, Z, spindle speed, motion state and line, placed on the daemon's ticks by
    their wall-clock times.  The part is cut from these (the same surface model, workpiece and
    station marking as the dry run); what the program asks for is the schedule without lead on
    the same phase, with the sync points as the daemon received them.  Ticks whose record was
    lost on the line are interpolated.

    Parameters
    ----------
    path : path
        The log.
    prepared : spindle_sync.prepare.Prepared, optional
        Default: re-prepared from the program and config names in the header.
    data : LogData, optional
        The log already read (:func:`read_log`).

    Returns
    -------
    spindle_sync.dryrun.DryRunResult
    """
    from actuator_rt.rt import TELEMETRY_DONE, TELEMETRY_HOMED, SchedulePlayer
    from spindle_sync import dryrun
    from spindle_sync.cnc_trace import MOTION_CODES, CncTrace
    from spindle_sync.cut_record import CutRecord
    from spindle_sync.ideal import IdealSetpoint
    from spindle_sync.workpiece import ToolApproach, Workpiece, infer_workpiece
    data = data if data is not None else read_log(path)
    h = data.header
    prepared = prepared or _prepare_from_header(h)
    dt = float(h.get("dt_s", prepared.actuator.plant.dt_s))
    rec = data.records
    t0, t1 = int(data.ticks[0]), int(data.ticks[-1])
    wall = _host_wall(data.ticks.astype(float), data.host_time_s, dt)
    cnc = data.cnc
    if cnc.size:
        # the run starts where the CNC's clock starts (the daemon idled while it was set up)
        origin_wall = float(np.min(cnc["wall_s"] - cnc["t_s"]))
        k0 = int(np.searchsorted(wall, origin_wall))
        t0 = int(data.ticks[min(k0, len(data.ticks) - 1)])
    ticks = np.arange(t0, t1 + 1, dtype=np.int64)
    n = ticks.size
    flags = rec[:, _COL["flags"]].astype(np.int64)
    homed_rec = (flags & TELEMETRY_HOMED) != 0
    # the spindle angle from the encoder phase, unwrapped over the homed records
    ph = rec[:, _COL["phase_rev"]]
    if homed_rec.any():
        hk = np.flatnonzero(homed_rec)
        d = np.diff(ph[hk])
        d -= np.round(d)
        ang_h = ph[hk[0]] + np.concatenate(([0.0], np.cumsum(d)))
        angle = np.interp(ticks, data.ticks[hk], ang_h)
        first_homed = int(data.ticks[hk[0]])
    else:
        angle = np.zeros(n)
        first_homed = t1 + 1
    valid = ticks >= first_homed
    # the CNC's reports on the daemon's ticks, by wall time
    wall_t = np.interp(ticks, data.ticks, wall)
    if cnc.size:
        c_t = cnc["t_s"].astype(float)
        c_w = cnc["wall_s"].astype(float)
        origin = np.min(c_w - c_t)                    # the CNC keeping up with the wall clock
        c_wall = np.maximum(c_w, origin + c_t)
        col = {k: cnc[k].astype(float)
               for k in ("x_mm", "z_mm", "rpm", "command_rpm", "state", "line", "sync")}
        x = np.interp(wall_t, c_wall, col["x_mm"])
        z = np.interp(wall_t, c_wall, col["z_mm"])
        rpm = np.interp(wall_t, c_wall, col["rpm"])
        j = np.clip(np.searchsorted(c_wall, wall_t, side="right") - 1, 0, len(c_wall) - 1)
        cmd = col["command_rpm"][j]
        state = col["state"][j].astype(np.int8)
        line = col["line"][j].astype(np.int32)
    else:
        x = z = rpm = cmd = np.zeros(n)
        state = np.full(n, MOTION_CODES["ended"], dtype=np.int8)
        line = np.zeros(n, dtype=np.int32)
    # before the first index: the angle from the CNC's speed, back from where the phase starts
    if first_homed > t0 and first_homed <= t1:
        k = first_homed - t0
        back = np.cumsum((rpm[:k][::-1] / 60.0) * dt)[::-1]
        angle[:k] = angle[k] - back
    # the sync points as the daemon had them
    sync = np.zeros(n, dtype=np.int64)
    for s in data.syncs:
        sync[max(int(s["tick"]) - t0, 0):] = int(s["index"])
    time_s = (ticks - t0 + 1) * dt
    speed = np.gradient(angle) / dt if n > 1 else np.zeros(n)

    def col_f(name):
        return np.interp(ticks, data.ticks, rec[:, _COL[name]])
    setpoint, position, command = col_f("setpoint_um"), col_f("position_um"), col_f("command_v")
    done = np.interp(ticks, data.ticks, (flags & TELEMETRY_DONE) != 0) >= 0.5
    trace = CncTrace(time_s=time_s, x_mm=x, z_mm=z,
                     speed_mm_per_s=np.hypot(np.gradient(x), np.gradient(z)) / dt if n > 1
                     else np.zeros(n),
                     state=state, command_rpm=cmd, rpm=rpm, angle_rev=angle,
                     encoder_count=np.zeros(n, dtype=np.uint32),
                     index_latch=np.zeros(n, dtype=np.uint32),
                     index_serial=np.zeros(n, dtype=np.uint32),
                     sync_index=sync.astype(np.int32), done=done, line=line)
    sched = prepared.schedule.schedule
    # the CNC's Z, as the sim backend gave it to the tick (a profile table along Z follows it)
    player = SchedulePlayer(sched).run(angle, speed, time_s, sync, valid, z)
    ideal = IdealSetpoint.of(prepared).run(angle, speed, time_s, sync, valid, z)
    wp = Workpiece(**h["workpiece"]) if h.get("workpiece") else \
        infer_workpiece(prepared.expansion.check.moves)
    surface = wp.surface()
    x_cut = ToolApproach(wp).x_mm(trace)
    record = CutRecord(surface)
    act_idx = player.active
    chip = record.cut_logged(angle, x_cut, position, z, act_idx)
    stop = data.event("stop") or {}
    alarm_ev = data.event("alarm")
    alarm = None
    if alarm_ev is not None:
        alarm = f"alarm {alarm_ev['code']}: {alarm_ev['message']}"
    elif stop.get("fault"):
        alarm = f"actuator {stop['fault']}"
    finished = bool(stop.get("finished")) and alarm is None
    options = dryrun.DryRunOptions(material=None, repetitive=bool(h.get("options", {}).get(
        "repetitive", True)), seed=int(h.get("options", {}).get("seed", 1)), workpiece=wp)
    return dryrun.DryRunResult(prepared, options, wp, surface, dt, trace, angle.copy(),
                               angle.copy(), setpoint, ideal.setpoint_um, ideal.gain, act_idx,
                               position, position.copy(), command, np.zeros(n), chip,
                               record.snapshots, alarm, finished, cnc_path_exact=False)


def live_section(data: LogData) -> dict:
    """The ``live`` part of a live run's metrics document: how it ended, what the link lost,
    how the daemon kept time.

    Parameters
    ----------
    data : LogData

    Returns
    -------
    dict
        ``finished``, ``alarm``, ``fault``, ``problems`` (a log without its ``stop`` event --
        a killed host -- says so here), ``telemetry_records``, ``telemetry_lost`` (ticks
        without a record, interpolated), ``telemetry_overflow``, ``rate_hz``, ``mode`` (the
        daemon's real-time mode) and ``timing`` (``clock``, ``stalls``, ``caught_up_ticks``,
        ``missed_ticks``, ``overruns``, ``max_latency_us``, and ``p99_us`` when the daemon was
        spawned: a stall on a host that is not real-time is counted, not hidden).
    """
    stop = data.event("stop")
    ready = (data.event("daemon") or {}).get("ready", {})
    span = int(data.ticks[-1] - data.ticks[0] + 1)
    problems = list((stop or {}).get("problems", []))
    if stop is None:
        problems.append(f"the log ends without its stop event (last telemetry at tick "
                        f"{int(data.ticks[-1])}): the run was cut short -- the host was killed "
                        f"or crashed; the report reads the log up to there")
    timing = dict(data.event("daemon_timing") or {})
    timing.pop("kind", None)
    timing.pop("event", None)
    exit_report = data.event("daemon_exit") or {}
    if exit_report:
        timing.update({k: exit_report[k] for k in ("p99_us", "max_us", "ticks", "stalls",
                                                   "caught_up_ticks", "missed_ticks",
                                                   "overruns", "clock", "mode")
                       if k in exit_report})
    stop = stop or {}
    return {"finished": bool(stop.get("finished")), "alarm": stop.get("alarm"),
            "fault": stop.get("fault"), "problems": problems,
            "telemetry_records": int(data.ticks.size),
            "telemetry_lost": span - int(data.ticks.size),
            "telemetry_overflow": stop.get("overflow"),
            "rate_hz": ready.get("rate_hz"), "mode": ready.get("mode"), "timing": timing}


def report_from_log(path, *, prepared=None, tolerances=None):
    """The dry-run report documents of a live run's log.

    Parameters
    ----------
    path : path
    prepared : spindle_sync.prepare.Prepared, optional
    tolerances : dict, optional
        Tolerances over those the run was given (``piezoturn report --tolerance``).

    Returns
    -------
    tuple
        ``(result, doc, extra)``: the rebuilt result, the metrics document (the dry run's
        schema, plus ``live``: :func:`live_section`) and the arrays for the plots.
    """
    from spindle_sync.metrics import compute_metrics
    data = read_log(path)
    result = result_from_log(path, prepared=prepared, data=data)
    doc, extra = compute_metrics(result, tolerances=tolerances)
    doc["live"] = live_section(data)
    doc["ok"] = bool(doc["ok"] and doc["live"]["finished"] and not doc["live"]["fault"]
                     and not doc["live"]["problems"])
    return result, doc, extra
