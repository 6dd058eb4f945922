"""Tests of spindle_sync.link.faultproxy: the proxy's own thread."""

import select
import threading

import pytest

from spindle_sync.link import faultproxy
from spindle_sync.link.faultproxy import FaultProxy


@pytest.mark.parametrize("kind", ["ptys", "sockets"])
def test_a_disconnect_just_before_the_proxy_waits_ends_its_thread_quietly(kind, monkeypatch):
    # disconnect() from another thread closes the ends between the proxy taking its list of
    # them and its select() on that list (seen once in CI: EBADF in the proxy's thread); made
    # certain here by disconnecting from inside the wait
    raised, proxies = [], []
    monkeypatch.setattr(threading, "excepthook", lambda args: raised.append(args.exc_value))
    real_select = select.select

    def select_after_a_disconnect(rlist, wlist, xlist, timeout):
        if proxies and not proxies[0].disconnected:
            proxies[0].disconnect()
        return real_select(rlist, wlist, xlist, timeout)
    monkeypatch.setattr(faultproxy.select, "select", select_after_a_disconnect)
    maker = FaultProxy.ptys if kind == "ptys" else FaultProxy.sockets
    proxies.append(maker(seed=0))
    proxies[0]._thread.join(timeout=2.0)
    assert not proxies[0]._thread.is_alive() and proxies[0].disconnected
    proxies[0].close()
    assert raised == []
