"""A live run: the program on the real-time daemon and a CNC, progress, a telemetry log, and the
same report as a dry run from that log.

:func:`run_live` takes a :class:`~spindle_sync.prepare.Prepared` program (checked, expanded,
scheduled) and

1. configures the daemon ``piezoturn-rtd`` (spawned on a pty, or at a given port) with the
   controller of the dry run (same law, same plant for the sim backend, the repetitive
   feedforward learning only while a profile is on, as the dry run does), uploads the
   PhaseSchedule, arms and starts it (its ops then wait for the CNC's sync points);
2. starts the mock CNC in its own process on a pty (:class:`spindle_sync.dnc.CncProcess`), or
   opens the serial port of a real one, and drip-feeds it the expanded CNC program over the DNC
   line protocol (XON/XOFF, :mod:`spindle_sync.dnc`);
3. relays in real time: the CNC's sync points and spindle speed to the daemon's control channel
   (the sim backend's spindle and encoder follow the CNC's), the daemon's *done* back to the CNC
   (``$DONE k``, the M66 / M159 handshake), a daemon fault to the CNC (``$ABORT``: the CNC
   alarms) -- the daemon has already retracted the tool;
4. shows progress on stderr (CNC block, sync point, spindle speed, tracking error) and writes
   everything to a telemetry log (JSON lines, ``docs/live-operation.md``).

:func:`result_from_log` rebuilds a :class:`~spindle_sync.dryrun.DryRunResult` from such a log
(the daemon's tool positions and spindle phase, the CNC's axes), so that
:func:`spindle_sync.metrics.compute_metrics` and :func:`spindle_sync.report.write_report` give
the same report as for a dry run (``piezoturn report LOG``).
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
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
        ``"mock"``: the mock CNC in its own process on a pty; else the serial port of a CNC
        speaking the DNC line protocol.
    decimation : int
        Telemetry every N-th tick (1: every tick, what the report needs best).
    silence_timeout_ms : int
        Host silence after which the daemon goes safe, ms.
    seed : int
        Noise seed of the simulated plant (sim backend).
    repetitive : bool
        Load the repetitive feedforward for programs with a profile (as the dry run).
    stall_fault_us : int or None
        Daemon ``--stall-fault-us`` (None: the daemon's default, 2 ms).
    chunk_ticks : int
        The mock CNC's step, ticks (25 = 5 ms: a PLC scan).
    max_time_s : float
        Give up after this much wall time, s.
    """
    rt: str = "spawn"
    cnc: str = "mock"
    decimation: int = 1
    silence_timeout_ms: int = 500
    seed: int = 1
    repetitive: bool = True
    stall_fault_us: int | None = None
    chunk_ticks: int = 25
    max_time_s: float = 600.0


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
    """
    finished: bool
    alarm: str | None
    fault: str | None
    problems: list
    log_path: str
    final: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """Completed without an alarm, a fault or a problem."""
        return self.finished and self.alarm is None and self.fault is None and not self.problems


class LiveLog:
    """The telemetry log of a live run, and what the relay needs to know from telemetry.

    Wraps :class:`spindle_sync.rtclient.TelemetryLog` (same file format) and keeps the latest
    record and the actuator's *done* index: after sync point ``k`` was given to the daemon at
    tick ``T`` (the control answer's tick + 2), a record of tick ``>= T`` with its done flag set
    means "done through ``k``", without it "done through ``k - 1``".

    Parameters
    ----------
    path : str
    header : dict
    """

    def __init__(self, path: str, header: dict):
        from spindle_sync.rtclient import TelemetryLog
        self._log = TelemetryLog(path, header=header)
        self._lock = threading.Lock()
        self.path = path
        self.last_record = None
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
            self.records += len(recs)
            last = recs[-1]
            if self.last_record is None or last[0] >= self.last_record[0]:
                self.last_record = last
            for r in recs:
                if r[0] >= self._sync_tick:
                    self._done = self._sync if r[6] & 4 else max(self._sync - 1, 0)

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

    def close(self) -> None:
        """Finish the file (renamed into place)."""
        self._log.close()


class _Progress:
    """The live progress line on stderr: in place on a terminal, a line a second otherwise."""

    def __init__(self, stream, enabled: bool):
        self.stream = stream
        self.enabled = enabled
        self.tty = enabled and hasattr(stream, "isatty") and stream.isatty()
        self._last = 0.0
        self._shown = False

    def show(self, text: str, *, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if not force and now - self._last < (0.2 if self.tty else 1.0):
            return
        self._last = now
        if self.tty:
            self.stream.write("\r" + text[:118].ljust(118))
        else:
            self.stream.write(text + "\n")
        self.stream.flush()
        self._shown = True

    def close(self) -> None:
        if self.tty and self._shown:
            self.stream.write("\n")
            self.stream.flush()


def _config_blob(prepared, options: LiveOptions) -> bytes:
    """The daemon's configuration: the prepared program's loop set-up, as the dry run loads it."""
    from actuator_rt.nonlinear_plant import NonlinearPlant
    from spindle_sync.rtclient import config_blob_from_setup
    return config_blob_from_setup(prepared.setup,
                                  plant=NonlinearPlant(prepared.actuator, seed=options.seed),
                                  repetitive=options.repetitive)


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
        The telemetry log to write (appears when the run is over).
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
        The daemon could not be started, connected or configured (nothing has moved).
    """
    from spindle_sync import rtclient as rc
    from spindle_sync.dnc import CncProcess, DncError, DncSender
    from spindle_sync.link import messages as msg
    if not prepared.ok:
        raise ValueError("the program has errors or an infeasible job: see its diagnostics")
    opt = options or LiveOptions()
    stream = stream or sys.stderr
    act = prepared.actuator
    dt = float(act.plant.dt_s)
    rate_hz = 1.0 / dt
    exp = prepared.expansion
    from spindle_sync.workpiece import infer_workpiece
    head = {"program": program_text, "filename": prepared.filename,
            "workpiece": infer_workpiece(exp.check.moves).as_dict(), "law": prepared.law, "dt_s": dt,
            "options": {"decimation": opt.decimation, "seed": opt.seed,
                        "repetitive": opt.repetitive, "rt": opt.rt, "cnc": opt.cnc},
            "started": time.time(), **(header or {})}
    log = LiveLog(log_path, head)
    progress = _Progress(stream, show_progress)
    problems: list[str] = []
    alarm = fault_words = None
    finished = False
    dp = client = cnc = cnc_port = None
    final: dict = {}
    try:
        args = [] if opt.stall_fault_us is None else ["--stall-fault-us", str(opt.stall_fault_us)]
        if opt.rt == "spawn":
            dp = rc.DaemonProcess(rate_hz=rate_hz, args=args)
            log.event("daemon", ready=dp.ready)
        client = rc.connect(dp.port if dp is not None else opt.rt, daemon=dp, telemetry=log)
        cfg = client.upload(_config_blob(prepared, opt), "config")
        client.configure(silence_timeout_ms=opt.silence_timeout_ms, decimation=opt.decimation,
                         config=cfg)
        sched = client.upload(prepared.schedule.schedule.to_bytes(), "schedule")
        client.arm(sched)
        client.start(sched[1])
        log.event("started", config_crc32=cfg[1], schedule_crc32=sched[1],
                  host_time_s=time.monotonic())
        if opt.cnc == "mock":
            cnc = CncProcess(machine_name, dt_s=dt, chunk_ticks=opt.chunk_ticks)
            fd = cnc.fd
        else:
            import serial
            try:
                cnc_port = serial.Serial(opt.cnc, 115200, timeout=0)   # 8N1, raw
            except (serial.SerialException, OSError) as exc:
                raise rc.RtError(f"cannot open the CNC's DNC port {opt.cnc}: {exc}") from None
            fd = cnc_port.fileno()
        sender = DncSender(fd, exp.program_text)
        t0 = time.monotonic()
        started = False
        last_rpm = None
        cnc_state = {"line": 0, "sync": 0, "rpm": 0.0, "t_s": 0.0}
        done_sent = 0
        n_faults = 0
        while True:
            now = time.monotonic()
            if now - t0 > opt.max_time_s:
                problems.append(f"the run took longer than {opt.max_time_s:g} s: stopped")
                break
            try:
                events = sender.poll(now)
            except DncError as exc:
                problems.append(str(exc))
                break
            ended = False
            for ev in events:
                f = ev.fields
                if ev.kind == "READY" and not started:
                    sender.command("$START")
                    started = True
                    log.event("cnc_start", dialect=f["dialect"], host_time_s=now)
                elif ev.kind == "P":
                    cnc_state.update(line=f["line"], sync=f["sync"], rpm=f["rpm"], t_s=f["t_s"])
                    log.event("cnc", **f)
                    if dp is not None and (last_rpm is None or abs(f["rpm"] - last_rpm) > 0.05):
                        dp.control_nowait(f"speed_rpm {f['rpm']:.4f}")
                        last_rpm = f["rpm"]
                elif ev.kind == "S":
                    if dp is not None:
                        r = dp.control(f"sync {f['index']}")
                        log.sync_given(f["index"], int(r.get("tick", 0)) + 2)
                    else:
                        log.sync_given(f["index"], 0)
                elif ev.kind == "B":
                    log.event("block", **f)
                elif ev.kind == "A":
                    alarm = f"{f['code']}: {f['message']}"
                    log.event("alarm", **f)
                    ended = True
                    if fault_words is None:
                        # the CNC stopped (a handshake timed out, an abort in the program): the
                        # actuator must not stay in the cut
                        client.abort("host_error")
                elif ev.kind == "E":
                    finished = True
                    log.event("end", **f)
                    ended = True
                if on_cnc_event is not None:
                    on_cnc_event(ev, dp, client)
            d = log.done_index
            if d != done_sent:
                sender.command(f"$DONE {d}")
                done_sent = d
            if len(client.faults) > n_faults:
                fl = client.faults[n_faults]
                n_faults = len(client.faults)
                fault_words = client.fault_words(fl)
                log.event("fault", name=msg.FAULTS.get(fl["fault"], str(fl["fault"])),
                          tick=fl["tick"], detail=fl["detail"], words=fault_words)
                sender.command(f"$ABORT actuator {msg.FAULTS.get(fl['fault'], fl['fault'])}")
            if dp is not None and dp.exited_words():
                problems.append(dp.exited_words())
                break
            if cnc is not None and cnc.proc.poll() is not None and not ended:
                problems.append(cnc.exited_words() or "the mock CNC stopped")
                break
            rec = log.last_record
            err = f"{rec[2] - rec[3]:+.3f} um" if rec is not None else "-"
            progress.show(f"live {prepared.filename}: {cnc_state['t_s']:6.2f} s, line "
                          f"{cnc_state['line']}, sync {cnc_state['sync']}, "
                          f"{cnc_state['rpm']:.0f} rpm, tracking error {err}")
            if ended:
                break
            time.sleep(0.001)
        # the daemon finishes the ops the CNC no longer waits for (the last retract)
        if finished and fault_words is None:
            end = time.monotonic() + 2.0
            while time.monotonic() < end and msg.STATES[client.status()["state"]] not in (
                    "done", "safe"):
                time.sleep(0.02)
        time.sleep(0.05)                   # the last telemetry
        if client is not None:
            st = client.status()
            log.event("daemon_status", **st)
            if st["fault"] and fault_words is None:
                fault_words = f"fault {msg.FAULTS.get(st['fault'], st['fault'])}"
        log.event("stop", finished=finished, alarm=alarm, fault=fault_words, problems=problems,
                  overflow=log.overflow, lost_on_line=log.lost_on_line,
                  host_time_s=time.monotonic())
    except rc.RtError as exc:
        problems.append(str(exc))
        log.event("stop", finished=False, alarm=alarm, fault=fault_words, problems=problems,
                  host_time_s=time.monotonic())
        if client is None:
            log.close()
            if dp is not None:
                dp.kill()
            raise
    finally:
        progress.close()
        if cnc is not None:
            cnc.stop()
        if cnc_port is not None:
            cnc_port.close()
        if client is not None:
            client.close()           # closes the log
        else:
            log.close()
        if dp is not None:
            try:
                final = dp.stop().get("final", {})
            except rc.RtError as exc:
                problems.append(str(exc))
    return LiveResult(finished and fault_words is None and not problems, alarm, fault_words,
                      problems, log_path, final)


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
    cnc : list of dict
        The CNC's ``@P`` reports.
    syncs : list of dict
        Sync points given to the daemon (``index``, ``tick``).
    events : list of dict
        Every other event line (``started``, ``alarm``, ``end``, ``fault``, ``stop``, ...).
    """
    header: dict
    ticks: np.ndarray
    records: np.ndarray
    host_time_s: np.ndarray
    cnc: list
    syncs: list
    events: list

    def event(self, kind: str) -> dict | None:
        """The last event of that kind, or None."""
        for e in reversed(self.events):
            if e.get("kind") == kind:
                return e
        return None


def read_log(path) -> LogData:
    """Parse a live run's telemetry log.

    Raises
    ------
    LiveError
        Not a log of a live run (no header, no telemetry).
    """
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise LiveError(f"cannot read the log {path}: {exc.strerror}") from None
    header = None
    by_tick: dict[int, tuple] = {}
    cnc, syncs, events = [], [], []
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            d = json.loads(line)
        except json.JSONDecodeError:
            raise LiveError(f"{path}:{n}: not a JSON line (is this a piezoturn run log?)") from None
        kind = d.get("kind")
        if kind == "header":
            header = d
        elif kind is None and "records" in d:
            t = float(d.get("host_time_s", math.nan))
            for r in d["records"]:
                # the first copy of a record (datagrams may come twice); arrival: its message's
                by_tick.setdefault(int(r[0]), (tuple(r[:7]), t))
        elif kind == "cnc":
            cnc.append(d)
        elif kind == "sync":
            syncs.append(d)
        else:
            events.append(d)
    if header is None or "program" not in header:
        raise LiveError(f"{path}: no header with the program: not the log of `piezoturn run`")
    if not by_tick:
        raise LiveError(f"{path}: no telemetry in the log (the run never started)")
    ticks = np.array(sorted(by_tick), dtype=np.int64)
    recs = np.array([by_tick[t][0] for t in ticks], dtype=float)
    host = np.array([by_tick[t][1] for t in ticks], dtype=float)
    return LogData(header, ticks, recs, host, cnc, syncs, events)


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


def result_from_log(path, *, prepared=None):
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

    Returns
    -------
    spindle_sync.dryrun.DryRunResult
    """
    from actuator_rt.rt import SchedulePlayer
    from actuator_rt.schedule import OpKind
    from spindle_sync import dryrun
    from spindle_sync.cnc_trace import MOTION_CODES, CncTrace
    from spindle_sync.cut_record import CutRecord
    from spindle_sync.ideal import IdealSetpoint
    from spindle_sync.workpiece import ToolApproach, Workpiece, infer_workpiece
    data = read_log(path)
    h = data.header
    prepared = prepared or _prepare_from_header(h)
    dt = float(h.get("dt_s", prepared.actuator.plant.dt_s))
    rec = data.records
    t0, t1 = int(data.ticks[0]), int(data.ticks[-1])
    wall = _host_wall(data.ticks.astype(float), data.host_time_s, dt)
    if data.cnc:
        # the run starts where the CNC's clock starts (the daemon idled while it was set up)
        origin_wall = min(c["wall_s"] - c["t_s"] for c in data.cnc)
        k0 = int(np.searchsorted(wall, origin_wall))
        t0 = int(data.ticks[min(k0, len(data.ticks) - 1)])
    ticks = np.arange(t0, t1 + 1, dtype=np.int64)
    n = ticks.size
    homed_rec = (rec[:, 6].astype(np.int64) & 1) == 1
    # the spindle angle from the encoder phase, unwrapped over the homed records
    ph = rec[:, 1]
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
    if data.cnc:
        c_t = np.array([c["t_s"] for c in data.cnc])
        c_w = np.array([c["wall_s"] for c in data.cnc])
        origin = np.min(c_w - c_t)                    # the CNC keeping up with the wall clock
        c_wall = np.maximum(c_w, origin + c_t)
        col = {k: np.array([c[k] for c in data.cnc], dtype=float)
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

    def col_f(i):
        return np.interp(ticks, data.ticks, rec[:, i])
    setpoint, position, command = col_f(2), col_f(3), col_f(4)
    done = np.interp(ticks, data.ticks, (rec[:, 6].astype(np.int64) >> 2) & 1) >= 0.5
    trace = CncTrace(time_s=time_s, x_mm=x, z_mm=z,
                     speed_mm_per_s=np.hypot(np.gradient(x), np.gradient(z)) / dt if n > 1
                     else np.zeros(n),
                     state=state, command_rpm=cmd, rpm=rpm, angle_rev=angle,
                     encoder_count=np.zeros(n, dtype=np.uint32),
                     index_latch=np.zeros(n, dtype=np.uint32),
                     index_serial=np.zeros(n, dtype=np.uint32),
                     sync_index=sync.astype(np.int32), done=done, line=line)
    sched = prepared.schedule.schedule
    player = SchedulePlayer(sched).run(angle, speed, time_s, sync, valid)
    ideal = IdealSetpoint.of(prepared).run(angle, speed, time_s, sync, valid)
    wp = Workpiece(**h["workpiece"]) if h.get("workpiece") else \
        infer_workpiece(prepared.expansion.check.moves)
    surface = wp.surface()
    x_cut = ToolApproach(wp).x_mm(trace)
    record = CutRecord(surface, {i for i, r in enumerate(sched.records())
                                 if r.kind == OpKind.PROFILE_ON})
    act_idx = player.active
    chip = record.cut_logged(angle, x_cut, position, z, act_idx, player.gain)
    snapshots, station_profile = record.snapshots, record.station_profile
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
                               snapshots, station_profile, alarm, finished)


def live_section(data: LogData) -> dict:
    """The ``live`` part of a live run's metrics document: how it ended, what the link lost.

    Parameters
    ----------
    data : LogData

    Returns
    -------
    dict
        ``finished``, ``alarm``, ``fault``, ``problems``, ``telemetry_records``,
        ``telemetry_lost`` (ticks without a record, interpolated), ``telemetry_overflow``,
        ``rate_hz``, ``mode`` (the daemon's real-time mode).
    """
    stop = data.event("stop") or {}
    ready = (data.event("daemon") or {}).get("ready", {})
    span = int(data.ticks[-1] - data.ticks[0] + 1)
    return {"finished": bool(stop.get("finished")), "alarm": stop.get("alarm"),
            "fault": stop.get("fault"), "problems": list(stop.get("problems", [])),
            "telemetry_records": int(data.ticks.size),
            "telemetry_lost": span - int(data.ticks.size),
            "telemetry_overflow": stop.get("overflow"),
            "rate_hz": ready.get("rate_hz"), "mode": ready.get("mode")}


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
    result = result_from_log(path, prepared=prepared)
    doc, extra = compute_metrics(result, tolerances=tolerances)
    doc["live"] = live_section(read_log(path))
    doc["ok"] = bool(doc["ok"] and doc["live"]["finished"] and not doc["live"]["fault"]
                     and not doc["live"]["problems"])
    return result, doc, extra
