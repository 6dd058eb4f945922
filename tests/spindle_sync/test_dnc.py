"""The DNC line protocol: XON/XOFF flow control, out-of-band commands, status lines, and the
mock CNC served on its end of a pty (in a thread, and in its own process)."""

import os
import threading
import time
import tty

import pytest

from gcode_ext.machine import MachineConfig
from spindle_sync.dnc import (XOFF, XON, CncProcess, DncError, DncSender, LineReceiver,
                              MockCncServer, format_status, parse_status)

PROGRAM = "\n".join(["G21 G18 G7 G90", "G94"] + [f"G1 X{100 - i * 0.01:.3f} Z{-i * 0.01:.3f} F600"
                                               for i in range(120)] + ["M2"])


def _pty():
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    return master, slave


def test_receiver_flow_control_and_commands():
    rx = LineReceiver(capacity_bytes=100, high_water_bytes=60, low_water_bytes=20,
                      lookahead_lines=2)
    assert rx.feed(b"%\nG0 X1\n") == [] and not rx.ready()   # a leading % starts the tape
    assert rx.feed(b"G0 X2\n$DONE 4\n") == ["$DONE 4"] and rx.ready()
    assert rx.flow() == b"" and rx.buffered_bytes == 12
    rx.feed(b"G1 X10 Z-5 F100 (fill the buffer past its mark)\n")
    assert rx.paused and rx.flow() == bytes((XOFF,))
    assert rx.flow() == b""                                   # said once
    while rx.buffered_bytes > 20:
        rx.pop_line()
    assert not rx.paused and rx.flow() == bytes((XON,))
    assert rx.overruns == 0
    rx.feed(b"x" * 120)                                       # a sender ignoring XOFF
    assert rx.overruns > 0
    rx2 = LineReceiver(lookahead_lines=5)
    rx2.feed(b"G0 X1\nM2\n%\n")
    assert rx2.ended and rx2.ready() and rx2.pop_line() == "G0 X1"


def test_status_lines_round_trip_and_reject_nonsense():
    line = format_status("P", 1.5, 1234.25, 50.0, -2.5, 1280.0, 1280.0, 1, 14, 3)
    st = parse_status(line)
    assert st.kind == "P" and st.fields["z_mm"] == -2.5 and st.fields["sync"] == 3
    assert parse_status("@E 3.5").fields == {"t_s": 3.5}
    for bad in ("G1 X1", "@Q 1", "@S 1", "@S a 1.0 2"):
        with pytest.raises(DncError):
            parse_status(bad)


def test_sender_obeys_xoff_and_delivers_every_line_once():
    """A small buffer drained slowly: the sender stops at XOFF, resumes at XON; every line
    arrives once, in order, without an overrun; a command sent meanwhile gets through."""
    master, slave = _pty()
    os.set_blocking(slave, False)
    rx = LineReceiver(capacity_bytes=400, high_water_bytes=200, low_water_bytes=80)
    sender = DncSender(master, PROGRAM, baud=1_000_000)
    os.write(slave, (format_status("READY", "linuxcnc", 400) + "\n").encode())
    got, commands, t_end = [], [], time.monotonic() + 20.0
    sent_command = False
    while not rx.ended and time.monotonic() < t_end:
        sender.poll()
        try:
            data = os.read(slave, 4096)
        except BlockingIOError:
            data = b""
        commands += rx.feed(data)
        flow = rx.flow()
        if flow:
            os.write(slave, flow)
        if rx.paused and not sent_command:
            sender.command("$DONE 1")              # out-of-band while the text is held
            sent_command = True
        if len(rx._lines) and time.monotonic() % 0.01 < 0.004:   # a slow consumer
            got.append(rx.pop_line())
        time.sleep(0.0005)
    while (line := rx.pop_line()) is not None:
        got.append(line)
    os.close(master)
    os.close(slave)
    assert got == PROGRAM.splitlines()
    assert sender.sent_all and sender.xoffs >= 1 and rx.overruns == 0
    assert rx.peak_bytes <= 400 and commands == ["$DONE 1"]


def _serve(program, *, done=True, abort_after_s=None, machine=None):
    """The mock CNC in a thread on a pty, as fast as it can; the host relays done at once."""
    master, slave = _pty()
    server = MockCncServer(slave, machine or MachineConfig(), speed=0.0)
    th = threading.Thread(target=server.serve, daemon=True)
    th.start()
    sender = DncSender(master, program)
    events, t0 = [], time.monotonic()
    while time.monotonic() - t0 < 30.0:
        for ev in sender.poll():
            events.append(ev)
            if ev.kind == "READY":
                sender.command("$START")
            if ev.kind == "S" and done:
                sender.command(f"$DONE {ev.fields['index']}")
        if abort_after_s is not None and time.monotonic() - t0 > abort_after_s:
            sender.command("$ABORT operator")
            abort_after_s = None
        if any(e.kind in ("A", "E") for e in events):
            break
        time.sleep(0.001)
    sender.command("$QUIT")
    th.join(timeout=5.0)
    os.close(master)
    os.close(slave)
    return events, server


HANDSHAKE = """G21 G18 G7 G90
G97 S600 M3
G0 X50 Z1
M150 P-5 Q2
M159 Q0.5
G1 Z-1 F300
M5
M2
"""


def test_served_cnc_runs_a_program_with_its_handshake():
    from gcode_ext.expand import expand_program
    text = expand_program(HANDSHAKE, filename="h.ngc").program_text
    events, server = _serve(text)
    kinds = [e.kind for e in events]
    assert kinds[0] == "READY" and kinds[-1] == "E"
    syncs = [e.fields["index"] for e in events if e.kind == "S"]
    assert syncs and syncs == sorted(syncs)
    pos = [e for e in events if e.kind == "P"]
    assert pos[-1].fields["z_mm"] == pytest.approx(-1.0, abs=1e-6)
    assert max(p.fields["rpm"] for p in pos) == pytest.approx(600.0, rel=0.01)
    assert server.rx.overruns == 0


def test_served_cnc_alarms_when_the_handshake_times_out():
    from gcode_ext.expand import expand_program
    text = expand_program(HANDSHAKE, filename="h.ngc").program_text
    events, _ = _serve(text, done=False)
    alarm = events[-1]
    assert alarm.kind == "A" and alarm.fields["code"] == "E_ABORT"
    assert "not done" in alarm.fields["message"]


def test_host_abort_stops_the_served_cnc():
    slow = "G21 G18 G7 G90\nG94\nG1 X10 Z-100 F10\nM2\n"     # a 10 min move
    events, _ = _serve(slow, abort_after_s=0.5)
    assert events[-1].kind == "A" and events[-1].fields["code"] == "E_HOST_ABORT"


def test_cnc_process_over_a_pty():
    cp = CncProcess(speed=0.0)
    sender = DncSender(cp.fd, "G21 G18 G7 G90\nG94\nG1 X10 Z-1 F600\nM2\n")
    events, t0 = [], time.monotonic()
    while time.monotonic() - t0 < 60.0 and not any(e.kind in "AE" for e in events):
        for ev in sender.poll():
            events.append(ev)
            if ev.kind == "READY":
                sender.command("$START")
        time.sleep(0.002)
    assert events[-1].kind == "E"
    assert cp.stop() == 0


def _read_for(fd, seconds):
    got, end = b"", time.monotonic() + seconds
    os.set_blocking(fd, False)
    while time.monotonic() < end:
        try:
            got += os.read(fd, 1024)
        except BlockingIOError:
            time.sleep(0.002)
        except OSError:
            break                                # the line closed
    return got


def test_host_watch_sends_the_abort_when_the_host_dies_and_not_when_stood_down():
    """A host holding a line is SIGKILLed: its watcher writes the abort sequence on the line
    (before the kernel has even closed the dead host's end); stood down, it writes nothing."""
    import subprocess
    import sys
    for stand_down in (False, True):
        master, slave = _pty()
        code = ("import sys, time\n"
                "from spindle_sync.dnc import HostWatch\n"
                f"w = HostWatch({slave}, b'$ABORT host died\\n')\n"
                f"print('ready', flush=True)\n"
                f"if {stand_down}: w.stop()\n"
                "time.sleep(60)\n")
        host = subprocess.Popen([sys.executable, "-c", code], pass_fds=(slave,),
                                stdout=subprocess.PIPE, text=True)
        assert host.stdout.readline().strip() == "ready"
        os.close(slave)
        time.sleep(0.1)
        host.kill()
        host.wait()
        got = _read_for(master, 1.0)
        os.close(master)
        assert (b"$ABORT host died\n" in got) == (not stand_down), got
