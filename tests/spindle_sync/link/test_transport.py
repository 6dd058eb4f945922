"""The reliable link (spindle_sync.link.transport), alone and through the fault proxy."""

import os
import random
import threading
import tty

import pytest

from spindle_sync.link import framing as fr
from spindle_sync.link import messages as m
from spindle_sync.link.faultproxy import FaultProxy, Faults
from spindle_sync.link.transport import (FdPort, Link, LinkLost, LinkMachine, LinkTiming,
                                         LOST_CAUSES)

FAST = LinkTiming(link_timeout_s=1.5)


# ---- the state machine with an injected clock ------------------------------------------------

def connected_pair(timing=LinkTiming()):
    host = LinkMachine(role="initiator", name="daemon", port_name="test", timing=timing, now=0.0)
    daemon = LinkMachine(role="responder", name="host", port_name="test", timing=timing, now=0.0)
    host.connect(nonce=42, now=0.0)
    assert daemon.input(host.output(0.0), 0.0)[0].kind == "reset"
    host.input(daemon.output(0.0), 0.0)
    assert host.state == daemon.state == "up"
    return host, daemon


def data_frames(raw):
    return [f for f in fr.Decoder().feed(raw) if f.kind == fr.KIND_DATA]


def test_retransmit_timeout_backs_off_to_the_maximum():
    host, _ = connected_pair(LinkTiming(keepalive_s=0.0))
    assert host.send(b"\x23", 0.0)
    times = []
    for i in range(4001):
        t = i / 1000
        if data_frames(host.output(t)):
            times.append(t)
    gaps = [b - a for a, b in zip(times, times[1:])]
    assert gaps[:5] == pytest.approx([0.1, 0.2, 0.4, 0.8, 1.0], abs=0.0015)   # 1 ms steps
    assert host.rto_s == pytest.approx(1.0)
    assert host.stats.tx_timeouts == len(times) - 1


def test_ack_restores_timeout_and_rtt_is_measured():
    host, daemon = connected_pair()
    for k in range(20):
        t = k * 0.05
        host.send(bytes((0x11, k)), t)
        daemon.input(host.output(t), t)
        host.input(daemon.output(t + 0.004), t + 0.004)   # 4 ms round trip
    assert host.srtt_s == pytest.approx(0.004, abs=1e-4)
    assert host.rto_s == pytest.approx(LinkTiming().rto_min_s)
    assert host.in_flight() == 0 and host.stats.tx_retransmits == 0


def test_window_limits_messages_in_flight():
    host, _ = connected_pair()
    assert all(host.send(b"\x11x", 0.0) for _ in range(fr.WINDOW))
    assert not host.send(b"\x11x", 0.0)
    assert len(data_frames(host.output(0.0))) == fr.WINDOW


def test_lost_frame_is_fast_retransmitted_after_a_nak():
    host, daemon = connected_pair()
    for k in range(4):
        host.send(bytes((0x11, k)), 0.0)
    frames = data_frames(host.output(0.0))
    got = daemon.input(b"".join(f.encode() for f in frames[1:]), 0.001)   # frame 0 lost
    assert got == [] and daemon.stats.rx_out_of_order == 3
    reply = daemon.output(0.001)
    assert [f.kind for f in fr.Decoder().feed(reply)] == [fr.KIND_NAK]
    host.input(reply, 0.002)
    resent = data_frames(host.output(0.002))          # long before the 100 ms timeout
    assert [f.seq for f in resent] == [0]
    got = daemon.input(resent[0].encode(), 0.003)
    assert [r.payload[1] for r in got] == [0, 1, 2, 3]
    host.input(daemon.output(0.003), 0.004)
    assert host.in_flight() == 0 and host.stats.tx_fast_retransmits == 1


def test_duplicates_are_delivered_once():
    host, daemon = connected_pair()
    host.send(b"\x11a", 0.0)
    raw = host.output(0.0)
    assert len(daemon.input(raw + raw, 0.001)) == 1
    assert len(daemon.input(raw, 0.002)) == 0
    assert daemon.stats.rx_duplicates == 2


def test_repeated_rst_keeps_the_session_and_initiator_reports_peer_reset():
    host, daemon = connected_pair()
    host.send(b"\x11a", 0.0)
    daemon.input(host.output(0.0), 0.0)
    rst = fr.encode_frame(fr.KIND_RST, 0, 0, (42).to_bytes(4, "little"))
    assert daemon.input(rst, 0.01) == [] and daemon.stats.sessions == 1
    assert fr.Decoder().feed(daemon.output(0.01))[0].kind == fr.KIND_RST_ACK
    host.input(fr.encode_frame(fr.KIND_RST, 0, 0, (7).to_bytes(4, "little")), 0.02)
    assert host.lost.cause == "peer_reset" and "restarted" in str(host.lost)


def test_lost_link_causes_in_plain_words():
    host, daemon = connected_pair(LinkTiming(link_timeout_s=2.0))
    assert host.check_lost(1.9) is None
    assert host.check_lost(2.0).cause == "peer_silent"
    assert "stopped or hung" in str(host.lost)

    host, daemon = connected_pair(LinkTiming(link_timeout_s=2.0))
    host.input(b"\x09\x00\x00\x11garbage\x7e" * 10, 1.0)
    assert host.check_lost(2.5).cause == "garbled"
    assert "baud rate" in str(host.lost)

    host, daemon = connected_pair(LinkTiming(link_timeout_s=2.0))
    host.send(b"\x11a", 0.0)
    host.output(0.0)                       # this frame never arrives
    for k in range(1, 30):
        t = k * 0.1
        host.input(daemon.output(t), t)    # the daemon keeps sending keepalives
        host.output(t)
        if host.check_lost(t):
            break
    assert host.lost.cause == "no_ack" and t == pytest.approx(2.0)
    assert set(LOST_CAUSES) >= {"peer_silent", "garbled", "no_ack", "port_closed"}


# ---- real ports ---------------------------------------------------------------------------------

def upload(host, daemon, blob, *, upload_id=5, timeout_s=30.0):
    """Send a chunked upload from host to daemon; return the messages the daemon received."""
    msgs = m.upload_messages(blob, upload_id=upload_id, blob_kind="schedule", chunk_bytes=200)
    errors = []

    def sender():
        try:
            for x in msgs:
                host.send(x, timeout_s=timeout_s)
            host.flush(timeout_s=timeout_s)
        except Exception as exc:   # reported by the main thread
            errors.append(exc)

    th = threading.Thread(target=sender)
    th.start()
    got = []
    waited = 0.0
    while len(got) < len(msgs) and not errors:
        r = daemon.recv(timeout_s=0.1)
        if r is None:
            waited += 0.1
            assert waited < timeout_s, f"only {len(got)} of {len(msgs)} messages arrived"
        elif r.kind == "data":
            got.append(m.decode(r.payload))
    th.join(timeout_s)
    assert not errors, errors
    return msgs, got


def check_upload(blob, msgs, got):
    assert [g.name for g in got] == [m.decode(x).name for x in msgs]
    chunks = [g for g in got if g.name == "upload_chunk"]
    assert [c.fields["chunk_index"] for c in chunks] == list(range(len(msgs) - 2))
    assert b"".join(c.fields["data"] for c in chunks) == blob
    assert got[0].fields["blob_crc32"] == m.blob_crc32(blob)


def test_chunked_upload_over_a_pty_pair():
    master, slave = os.openpty()
    daemon = Link(FdPort(master), role="responder", name="host")
    host = Link.open(os.ttyname(slave), name="daemon")
    os.close(slave)
    try:
        host.connect(timeout_s=2.0)
        assert daemon.recv(timeout_s=2.0).kind == "reset"
        blob = random.Random(1).randbytes(40_000)
        check_upload(blob, *upload(host, daemon, blob))
        assert host.stats.tx_retransmits == 0 and daemon.stats.rx_duplicates == 0
    finally:
        host.close()
        daemon.close()


ALL_FAULTS = Faults(drop=0.05, corrupt=0.05, duplicate=0.05, reorder=0.05, garbage=0.02,
                    delay_max_s=0.003, stall_after_frames=(60,), stall_s=1.0)


@pytest.mark.parametrize("kind, seed", [("ptys", 3), ("sockets", 4)])
def test_chunked_upload_survives_faults(kind, seed):
    maker = FaultProxy.ptys if kind == "ptys" else FaultProxy.sockets
    with maker(ALL_FAULTS, seed=seed) as proxy:
        host = Link.open(proxy.url_a, name="daemon", timing=FAST)
        daemon = Link.open(proxy.url_b, role="responder", name="host", timing=FAST)
        try:
            host.connect(timeout_s=5.0)
            blob = random.Random(seed).randbytes(30_000)
            msgs, got = upload(host, daemon, blob)
            check_upload(blob, msgs, got)
        finally:
            host.close()
            daemon.close()
        s = proxy.stats["a_to_b"]
        assert min(s.dropped, s.corrupted, s.duplicated, s.reordered, s.stalled) > 0, s
        assert host.stats.tx_retransmits > 0
        assert daemon.stats.rx_duplicates > 0


def test_disconnect_is_reported_on_both_ends():
    with FaultProxy.ptys(seed=0) as proxy:
        host = Link.open(proxy.url_a, name="daemon", timing=FAST)
        daemon = Link.open(proxy.url_b, role="responder", name="host", timing=FAST)
        try:
            host.connect(timeout_s=2.0)
            proxy.disconnect()
            with pytest.raises(LinkLost) as err:
                for _ in range(100):
                    host.send(b"\x23", timeout_s=3.0)
                    host.flush(timeout_s=3.0)
            assert err.value.cause in ("port_closed", "peer_silent")
            assert "unplugged" in str(err.value) or "disconnected" in str(err.value)
            with pytest.raises(LinkLost):
                while daemon.recv(timeout_s=3.0) is not None:
                    pass
        finally:
            host.close()
            daemon.close()


def test_long_stall_is_a_silent_peer():
    with FaultProxy.ptys(Faults(stall_after_frames=(3,), stall_s=5.0), seed=0) as proxy:
        host = Link.open(proxy.url_a, name="daemon", timing=FAST)
        daemon = Link.open(proxy.url_b, role="responder", name="host", timing=FAST)
        try:
            host.connect(timeout_s=2.0)
            with pytest.raises(LinkLost) as err:
                host.recv(timeout_s=4.0)
            assert err.value.cause == "peer_silent"
            assert "nothing received from the daemon" in str(err.value)
        finally:
            host.close()
            daemon.close()


def test_no_answer_and_port_open_failure():
    master, slave = os.openpty()
    tty.setraw(slave)                      # an open port with nobody answering
    host = Link(FdPort(master), name="daemon")
    try:
        with pytest.raises(LinkLost) as err:
            host.connect(timeout_s=0.3)
        assert err.value.cause == "no_answer" and "not running" in str(err.value)
    finally:
        host.close()
        os.close(slave)
    with pytest.raises(LinkLost) as err:
        Link.open("/dev/piezoturn-no-such-port")
    assert err.value.cause == "port_open_failed" and "unplugged" in str(err.value)


def test_a_starved_receiver_is_no_gap_on_the_line():
    """The inter-byte gap counts from when the receiver found the line empty: a frame read in
    two parts 100 ms apart, with nothing found empty between (the receiver was kept from
    running; the bytes waited in its buffer), is accepted; the same with an empty read between
    (the line itself paused) is rejected, as the spec says (docs/protocol.md, section 1)."""
    for idle_between, delivered in ((False, 1), (True, 0)):
        host, daemon = connected_pair(LinkTiming(keepalive_s=0.0))
        assert daemon.send_datagram(m.encode("heartbeat_echo", counter=7, host_time_us=1,
                                             state=0, fault=0), 1.0)
        raw = daemon.output(1.0)
        host.input(raw[:10], 1.0)
        if idle_between:
            host.input(b"", 1.005)                    # found nothing to read
        got = host.input(raw[10:], 1.100)
        assert len([g for g in got if g.kind == "datagram"]) == delivered
        assert host.decoder.stats.gap_resets == (1 if idle_between else 0)
