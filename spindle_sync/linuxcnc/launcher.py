"""Start LinuxCNC headless with the piezoturn kit, run expanded programs on it, shut it down.

:class:`LinuxCncSession` does what an integrator does by hand, in order:

1. **up** -- check that this build's HAL realtime components (``piezoturn``, ``pz_plant``) are
   installed where LinuxCNC loads modules from (installing them when this process is root,
   :mod:`~spindle_sync.linuxcnc.components`), copy ``configs/linuxcnc/`` and the loader
   (``pz_loader.py``) into a fresh run directory owned by the LinuxCNC user, fill in the INI's
   ``[PIEZOTURN]`` section and the linuxcncrsh port, listen for the loader
   (:class:`~spindle_sync.linuxcnc.loader_link.LoaderLink`), start ``linuxcnc`` -- as the
   unprivileged user through ``runuser`` when this process is root (``rtapi_app`` refuses root)
   -- wait for linuxcncrsh and the loader, download the simulated actuator (``pz_plant``) and
   a first configuration of the loop, then leave e-stop, switch the machine on and home it;
2. **run** -- check, expand and schedule the program (:func:`spindle_sync.prepare.prepare`, the
   same as ``piezoturn simulate``), download its configuration and schedule blobs
   (:func:`~spindle_sync.linuxcnc.blobs.program_blobs`), zero the sync index by MDI
   (``M68 E0 Q0``: the last program left its last index there), arm the schedule, open the
   expanded program in AUTO mode and run it, polling linuxcncrsh for the program status and
   operator messages until LinuxCNC is idle again; ``piezoturn``'s telemetry records (one per
   tick of ``piezoturn.update``) are the run's telemetry;
3. **down** -- linuxcncrsh ``shutdown`` (LinuxCNC then unloads HAL and the loader), waiting for
   the ``linuxcnc`` script to end; if it does not within the timeout its process group (which
   this session started) is terminated.

Only one HAL runs per computer: :meth:`LinuxCncSession.up` holds piezoturn's HAL lock
(:class:`~spindle_sync.linuxcnc.hal_lock.HalLock`) until :meth:`~LinuxCncSession.down`, and waits
(``wait_s``) or refuses while another LinuxCNC or HAL runs, instead of letting the ``linuxcnc``
script "clean up" someone else's.
"""

from __future__ import annotations

import os
import pwd
import re
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from spindle_sync.config import configs_dir
from spindle_sync.linuxcnc import components
from spindle_sync.linuxcnc.hal_lock import HalBusy, HalLock
from spindle_sync.linuxcnc.loader_link import TARGET_LOOP, TARGET_PLANT, LoaderError, LoaderLink
from spindle_sync.linuxcnc.rsh import RshClient, RshError

__all__ = ["LinuxCncSession", "LinuxCncRun", "LinuxCncError", "linuxcnc_available",
           "kit_dir", "DEFAULT_USER", "render_ini"]

DEFAULT_USER = "lcnc"
"""The unprivileged user LinuxCNC runs as when this process is root."""

_LOADER = Path(__file__).resolve().parent / "pz_loader.py"
_SYSTEM_PYTHON = "/usr/bin/python3"
_BASE_PROGRAM = "M2\n"
"""The program whose configuration the loop gets at start-up (no job, no feedforward)."""


class LinuxCncError(RuntimeError):
    """LinuxCNC could not be started, driven or stopped; the message says what to do."""


def kit_dir() -> Path:
    """The machine kit directory (``configs/linuxcnc``).

    Returns
    -------
    pathlib.Path
    """
    return configs_dir() / "linuxcnc"


def linuxcnc_available() -> str | None:
    """Why the LinuxCNC kit cannot run here, or None when it can.

    Returns
    -------
    str or None
        The reason (for a message or a test skip), e.g. ``"linuxcnc not installed (...)"``.
    """
    for prog in ("linuxcnc", "halcmd", "linuxcncrsh"):
        if shutil.which(prog) is None:
            return (f"{prog} not found: install Debian's linuxcnc-uspace "
                    f"(apt-get install linuxcnc-uspace)")
    probe = subprocess.run([_SYSTEM_PYTHON, "-c", "import hal"], capture_output=True)
    if probe.returncode != 0:
        return f"{_SYSTEM_PYTHON} cannot import LinuxCNC's hal module"
    return components.unavailable()


def render_ini(text: str, values: dict[str, str], *, port: int) -> str:
    """The kit's INI with ``[PIEZOTURN]`` keys replaced and the linuxcncrsh port set.

    Parameters
    ----------
    text : str
        The INI.
    values : dict
        ``[PIEZOTURN]`` key -> value.
    port : int
        linuxcncrsh port.

    Returns
    -------
    str

    Examples
    --------
    >>> ini = "[DISPLAY]\\nDISPLAY = linuxcncrsh --port 5007\\n[PIEZOTURN]\\nSOCKET = ./a\\n"
    >>> print(render_ini(ini, {"SOCKET": "/tmp/x.sock"}, port=5100), end="")
    [DISPLAY]
    DISPLAY = linuxcncrsh --port 5100
    [PIEZOTURN]
    SOCKET = /tmp/x.sock
    """
    out, section = [], None
    for line in text.splitlines():
        m = re.match(r"\s*\[(\w+)\]", line)
        if m:
            section = m.group(1)
        key = line.split("=", 1)[0].strip() if "=" in line and not line.lstrip().startswith("#") else None
        if section == "PIEZOTURN" and key in values:
            line = f"{key} = {values[key]}"
        elif section == "DISPLAY" and key == "DISPLAY":
            line = f"DISPLAY = linuxcncrsh --port {int(port)}"
        out.append(line)
    return "\n".join(out) + "\n"


@dataclass
class LinuxCncRun:
    """One program run on LinuxCNC.

    Attributes
    ----------
    program : str
        The extended program's path.
    prepared : spindle_sync.prepare.Prepared
    ticks : dict
        ``piezoturn``'s telemetry from the arming of the job to its end, one array per field of
        :data:`~spindle_sync.linuxcnc.loader_link.RECORD_DTYPE` (one row per tick).
    errors : list of str
        LinuxCNC's operator error messages during the run, in order.
    messages : list of str
        Operator display / text messages.
    status : str
        ``"finished"`` (LinuxCNC ran to the end with no error), ``"error"`` (it stopped with an
        error message), ``"estop"`` (it ended in e-stop or machine off: the operator, or the
        add-on's ``fault-out`` opening the e-stop chain), ``"timeout"`` (still running at the
        time limit: aborted).
    wall_s : float
        Wall time from ``set run`` to idle, s.
    preview_ticks : int
        The loop's ZPETC preview: its op progress leads its set-point by this many ticks.
    realtime : dict
        Where the tick ran: component, function, thread and its period, the RTAPI flavour.
    """
    program: str
    prepared: object
    ticks: dict
    errors: list = field(default_factory=list)
    messages: list = field(default_factory=list)
    status: str = "finished"
    wall_s: float = 0.0
    preview_ticks: int = 0
    realtime: dict = field(default_factory=dict)


class LinuxCncSession:
    """LinuxCNC with the kit and the add-on's realtime components, headless.

    Parameters
    ----------
    machine : gcode_ext.machine.MachineConfig, optional
        Default: ``configs/machines/linuxcnc-sim-lathe.toml``.
    user : str, optional
        Who runs LinuxCNC when this process is root (default :data:`DEFAULT_USER`, created by
        :meth:`ensure_user` if missing); ignored otherwise (it runs as the caller).
    port : int
        linuxcncrsh port on localhost.
    run_dir : path, optional
        Where the kit is copied; default a new temporary directory.
    keep : bool
        Keep the run directory after :meth:`down` (logs, LinuxCNC's files).
    law : str
        Feedback law of the loop for the whole session (one of ``actuator_rt.setup.LAWS``).
    base_period_ns : int
        The kit's ``[EMCMOT]BASE_PERIOD``: the thread ``piezoturn.update`` runs in.
    """

    def __init__(self, *, machine=None, user: str | None = None, port: int = 5007,
                 run_dir=None, keep: bool = False, law: str = "rst+zpetc",
                 base_period_ns: int = 200_000):
        from gcode_ext.machine import MachineConfig
        from spindle_sync.config import load_config
        self.machine = machine or load_config("machines", "linuxcnc-sim-lathe", MachineConfig)
        self.user = user or DEFAULT_USER
        self.port = int(port)
        self.keep = keep
        self.law = law
        self.base_period_ns = int(base_period_ns)
        self._run_dir_arg = Path(run_dir) if run_dir is not None else None
        self.run_dir: Path | None = None
        self.proc: subprocess.Popen | None = None
        self.link: LoaderLink | None = None
        self.rsh: RshClient | None = None
        self.startup_s = 0.0
        self.installed: list[Path] = []
        self._hal_lock = HalLock()

    # -------------------------------------------------------------------------------- up
    @staticmethod
    def ensure_user(name: str) -> None:
        """Create the unprivileged LinuxCNC user (root only) if it does not exist."""
        try:
            pwd.getpwnam(name)
        except KeyError:
            subprocess.run(["useradd", "-m", name], check=True, capture_output=True)

    def _as_user(self) -> tuple[list[str], dict]:
        env = {"PATH": "/usr/local/bin:/usr/bin:/bin:/usr/sbin:/sbin", "LANG": "C.UTF-8"}
        if os.geteuid() == 0:
            self.ensure_user(self.user)
            home = pwd.getpwnam(self.user).pw_dir
            env.update(HOME=home, USER=self.user, LOGNAME=self.user)
            return ["runuser", "-u", self.user, "--"], env
        env["HOME"] = os.environ.get("HOME", "/tmp")
        return [], env

    def _prepare_dir(self) -> Path:
        if self._run_dir_arg is not None:
            d = self._run_dir_arg
            if d.exists():
                shutil.rmtree(d)
            d.mkdir(parents=True)
        else:
            d = Path(tempfile.mkdtemp(prefix="piezoturn-lcnc-"))
        for f in kit_dir().iterdir():
            if f.is_file():
                shutil.copy2(f, d / f.name)
        shutil.copy2(_LOADER, d / _LOADER.name)
        (d / "nc_files").mkdir()
        ini = d / "piezoturn-lathe.ini"
        ini.write_text(render_ini(ini.read_text(), {
            "PYTHON": _SYSTEM_PYTHON, "LOADER": str(d / _LOADER.name),
            "SOCKET": str(d / "piezoturn.sock")}, port=self.port))
        if os.geteuid() == 0:
            self.ensure_user(self.user)
            pw = pwd.getpwnam(self.user)
            for p in [d, *d.rglob("*")]:
                os.chown(p, pw.pw_uid, pw.pw_gid)
        return d

    def _components_current(self) -> None:
        """This build's modules where rtapi_app loads them (installed when we are root)."""
        try:
            stale = components.check_installed()
            if stale and os.geteuid() == 0:
                self.installed = components.install()
            elif stale:
                raise LinuxCncError(f"the installed HAL component(s) {', '.join(stale)} are not "
                                    f"this build's: run 'sudo piezoturn linuxcnc install'")
        except components.ComponentError as exc:
            raise LinuxCncError(str(exc)) from None

    def up(self, timeout_s: float = 60.0, *, wait_s: float = 0.0) -> None:
        """Start LinuxCNC with the kit and bring the machine to a homed, enabled state.

        Parameters
        ----------
        timeout_s : float
            For LinuxCNC to come up, s.
        wait_s : float
            How long to wait for another LinuxCNC or HAL on this computer to end first, s
            (0: refuse at once).

        Raises
        ------
        LinuxCncError
            LinuxCNC or the components missing, LinuxCNC already running, or not up in time
            (the log's tail is in the message).
        """
        why = linuxcnc_available()
        if why:
            raise LinuxCncError(why)
        try:
            self._hal_lock.take(wait_s)
        except HalBusy as exc:
            raise LinuxCncError(f"{exc}: wait for it to end, or stop it with 'piezoturn "
                                f"linuxcnc down' (a bare HAL: 'halrun -U')") from None
        try:
            self._components_current()
            t0 = time.monotonic()
            self.run_dir = self._prepare_dir()
            self.link = LoaderLink(self.run_dir / "piezoturn.sock")
            prefix, env = self._as_user()
            with open(self.run_dir / "linuxcnc.log", "wb") as log:
                self.proc = subprocess.Popen(
                    prefix + ["linuxcnc", str(self.run_dir / "piezoturn-lathe.ini")],
                    cwd=self.run_dir, env=env, stdout=log, stderr=subprocess.STDOUT,
                    stdin=subprocess.DEVNULL, start_new_session=True)
        except BaseException:
            self.down()
            raise
        deadline = t0 + timeout_s
        try:
            self.rsh = self._connect_rsh(deadline)
            if not self.link.connected.wait(max(0.1, deadline - time.monotonic())):
                raise LinuxCncError("the HAL loader (pz_loader.py) did not connect")
            self._configure()
            self._enable(deadline)
        except (LinuxCncError, RshError, LoaderError, OSError) as exc:
            tail = self.log_tail()
            self.down()
            raise LinuxCncError(f"LinuxCNC did not come up: {exc}\n{tail}") from None
        self.startup_s = time.monotonic() - t0

    def _prepare(self, text: str, filename: str):
        from spindle_sync.prepare import prepare
        # the component has no Z pin yet: a table varying along Z is refused
        return prepare(text, filename=filename, machine=self.machine, law=self.law, z_input=False)

    def _configure(self) -> None:
        """The simulated actuator and a first loop configuration (no job yet)."""
        from spindle_sync.linuxcnc.blobs import program_blobs
        config, _ = program_blobs(self._prepare(_BASE_PROGRAM, "<piezoturn linuxcnc up>"))
        self.link.upload(TARGET_PLANT, "config", config)
        self.link.upload(TARGET_LOOP, "config", config)

    def _connect_rsh(self, deadline: float) -> RshClient:
        while True:
            if self.proc.poll() is not None:
                raise LinuxCncError(f"linuxcnc exited with status {self.proc.returncode}")
            try:
                return RshClient(port=self.port, timeout_s=5.0)
            except (OSError, RshError):
                if time.monotonic() > deadline:
                    raise LinuxCncError(f"no linuxcncrsh on port {self.port}") from None
                time.sleep(0.25)

    def _wait(self, what: str, get: str, want: str, deadline: float) -> None:
        while True:
            value = self.rsh.get(get)
            if value.upper().startswith(want):
                return
            if time.monotonic() > deadline:
                raise LinuxCncError(f"{what}: '{get}' is {value!r}, wanted {want!r}")
            time.sleep(0.05)

    def _enable(self, deadline: float) -> None:
        # The e-stop chain holds LinuxCNC in e-stop while piezoturn.fault-out is true: retry
        while True:
            self.rsh.set("estop", "off")
            self.rsh.set("machine", "on")
            if self.rsh.get("machine").upper() == "ON":
                break
            if time.monotonic() > deadline:
                raise LinuxCncError("the machine does not switch on (e-stop chain open: is "
                                    "piezoturn.fault-out false? piezoturn.fault-code is "
                                    f"{self.link.pin('piezoturn.fault-code')})")
            time.sleep(0.2)
        self.rsh.set("mode", "manual")
        self.rsh.set("home", "-1")
        self._wait("homing", "joint_homed", "YES YES", deadline)

    def enable(self, timeout_s: float = 10.0) -> None:
        """Leave e-stop and switch the machine on again (after :meth:`estop`)."""
        self._enable(time.monotonic() + timeout_s)

    def estop(self) -> None:
        """Put LinuxCNC into e-stop (as the operator's button would)."""
        self.rsh.set("estop", "on")

    # ------------------------------------------------------------------------------- run
    def _mdi(self, line: str, deadline: float) -> None:
        self.rsh.set("mode", "mdi")
        self.rsh.set("mdi", line)
        self._wait(f"MDI {line}", "program_status", "IDLE", deadline)

    def _arm(self, prepared, withhold_from: int | None, deadline: float) -> None:
        """Download the job and arm it once the sync index reads 0."""
        from spindle_sync.linuxcnc.blobs import program_blobs
        config, schedule = program_blobs(prepared)
        self.link.upload(TARGET_LOOP, "config", config)
        crc = self.link.upload(TARGET_LOOP, "schedule", schedule)
        self.link.set_pin("piezoturn.withhold-from", int(withhold_from or 0))
        # the last program left its last index on the analog output: zero it; piezoturn arms
        # only at 0 (else the new job would start at once)
        self._mdi(f"M68 E{self.machine.linuxcnc.sync_analog_out} Q0", deadline)
        while self.link.latest is None or int(self.link.latest["sync"]) != 0:
            if time.monotonic() > deadline:
                raise LinuxCncError("piezoturn does not see the sync index go to 0")
            time.sleep(0.01)
        self.link.command("arm", crc, record=True)

    def _poll(self, t0: float, timeout_s: float, during) -> tuple[str, list, list]:
        errors, messages, status, seen_running = [], [], "finished", False
        while True:
            st = self.rsh.get("program_status").upper()
            err = self.rsh.get("error")
            if err and err.upper() != "OK" and err != "File not open":
                # 'File not open' is a stale answer linuxcncrsh gives right after 'set run'
                if not errors or errors[-1] != err:
                    errors.append(err)
            for what in ("operator_display", "operator_text"):
                msg = self.rsh.get(what)
                if msg and msg.upper() != "OK" and (not messages or messages[-1] != msg):
                    messages.append(msg)
            if st == "RUNNING":
                seen_running = True
            if during is not None:
                during(self, self.link.latest)
            if seen_running and st == "IDLE":
                return status, errors, messages
            if time.monotonic() - t0 > timeout_s:
                self.rsh.set("abort")
                return "timeout", errors, messages
            time.sleep(0.05)

    def run(self, program, *, timeout_s: float = 120.0, withhold_from: int | None = None,
            during=None) -> LinuxCncRun:
        """Run one extended program on LinuxCNC, unchanged after expansion.

        Parameters
        ----------
        program : path
            The extended program (M150-M159).
        timeout_s : float
            LinuxCNC must be idle again within this, s (then the program is aborted).
        withhold_from : int, optional
            Fault injection: ``piezoturn.withhold-from``, the component never reports sync
            index ``withhold_from`` or later done (the CNC's handshake times out).
        during : callable, optional
            Called as ``during(session, latest_record)`` while the program runs (every poll);
            tests use it to press e-stop at a chosen moment.

        Returns
        -------
        LinuxCncRun

        Raises
        ------
        LinuxCncError
            The program has errors (nothing runs), a component refused the job, or LinuxCNC
            is not up.
        """
        from spindle_sync.linuxcnc.blobs import preview_ticks
        if self.rsh is None:
            raise LinuxCncError("LinuxCNC is not up")
        path = Path(program)
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise LinuxCncError(f"{path}: cannot read the program ({exc})") from None
        prepared = self._prepare(text, str(path))      # M156 finds profiles/ beside it
        if not prepared.ok:
            raise LinuxCncError(f"{path}: the program has errors:\n" + "\n".join(
                d.format() if hasattr(d, "format") else str(d)
                for d in prepared.diagnostics.items))
        target = self.run_dir / "nc_files" / f"{path.stem}.cnc.{self.machine.program_extension}"
        target.write_text(prepared.expansion.program_text, encoding="utf-8")
        os.chmod(target, 0o644)
        deadline = time.monotonic() + 30.0
        self.rsh.get("error")                   # forget errors from before this run
        if self.rsh.get("machine").upper() != "ON":
            self._enable(deadline)
        try:
            self._arm(prepared, withhold_from, deadline)
        except LoaderError as exc:
            self.link.stop_recording()
            raise LinuxCncError(f"{path}: {exc}") from None
        self.rsh.set("mode", "auto")
        self.rsh.set("open", str(target))
        t0 = time.monotonic()
        self.rsh.set("run")
        status, errors, messages = self._poll(t0, timeout_s, during)
        wall = time.monotonic() - t0
        time.sleep(0.3)        # let the component record the end (retract after an abort)
        if status == "finished" and self.rsh.get("machine").upper() != "ON":
            status = "estop"
        elif errors and status == "finished":
            status = "error"
        ticks = self.link.stop_recording()
        return LinuxCncRun(str(path), prepared, ticks, errors, messages, status, wall,
                           preview_ticks(prepared), self.realtime())

    def realtime(self) -> dict:
        """Where the tick runs: component, function, thread, period, RTAPI (for the report)."""
        hello = (self.link.hello if self.link is not None else None) or {}
        return {"component": "piezoturn", "function": "piezoturn.update",
                "thread": "base-thread", "period_ns": self.base_period_ns,
                "rtapi_realtime": bool(hello.get("is_rt", False)),
                "kernel": hello.get("kernel", ""), "loader": "pz_loader.py (HAL streams)"}

    # ------------------------------------------------------------------------------ down
    def log_tail(self, n: int = 20) -> str:
        """The last lines of LinuxCNC's log (its stdout and stderr)."""
        if self.run_dir is None or not (self.run_dir / "linuxcnc.log").exists():
            return ""
        lines = (self.run_dir / "linuxcnc.log").read_text(errors="replace").splitlines()
        return "\n".join(lines[-n:])

    def down(self, timeout_s: float = 30.0) -> int | None:
        """Shut LinuxCNC down and close the loader's link.

        Returns
        -------
        int or None
            The ``linuxcnc`` script's exit status (None if it was never started).
        """
        rc = None
        if self.rsh is not None:
            try:
                self.rsh.shutdown()
            except OSError:
                pass
            self.rsh.close()
            self.rsh = None
        if self.proc is not None:
            try:
                rc = self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                # our own process group (start_new_session): the linuxcnc script cleans up on TERM
                os.killpg(self.proc.pid, signal.SIGTERM)
                try:
                    rc = self.proc.wait(15.0)
                except subprocess.TimeoutExpired:
                    os.killpg(self.proc.pid, signal.SIGKILL)
                    rc = self.proc.wait(5.0)
            self.proc = None
        if self.link is not None:
            self.link.close()
            self.link = None
        if self.run_dir is not None and not self.keep:
            shutil.rmtree(self.run_dir, ignore_errors=True)
        self._hal_lock.release()          # LinuxCNC (and its HAL) are down: the next may start
        return rc

    def __enter__(self) -> "LinuxCncSession":
        self.up()
        return self

    def __exit__(self, *exc) -> None:
        self.down()


def port_free(port: int) -> bool:
    """True when nothing listens on localhost ``port``."""
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", int(port))) != 0
