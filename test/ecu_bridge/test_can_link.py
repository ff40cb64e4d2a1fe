"""The CAN link between processes (issue 14 item 4) and the python-can port on it: framing, a bus across
processes, cutting and restoring it, reconnecting after the link process is gone, BLF/ASC logs that python-can
reads back, and socketcan on a vcan where the kernel has one.

Success means: frames cross between processes unchanged and in order; garbage bytes never become frames; a cut
bus carries nothing and a restored one carries again; a port whose link died reconnects by itself (back-off)
once a link is back at the same path; a port that stops reading loses whole frames, never its bus (a
frame cut short on the link is a malformed frame, not a lost adapter); the logs hold every frame sent and received with its ID and data."""
from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import textwrap
import time
import tty

import can
import pytest

from can_link_util import start_link, stop
from ecu_bridge_node.can_io import CanPort
from ecu_bridge_node.can_link import split_frames
from ecu_bridge_node.core.backoff import Backoff
from ecu_bridge_node.core.codec import Frame


def _serial_frame(fid: int, data: bytes) -> bytes:
    return bytes([0xAA, 0, 0, 0, 0, len(data)]) + fid.to_bytes(4, "little") + data + bytes([0xBB])


def test_split_frames_resynchronises_on_garbage():
    a, b = _serial_frame(0x100, bytes(range(8))), _serial_frame(0x7FF, b"")
    buf = bytearray(b"\x01\x02" + a + b"\xAA\x00\x00\x00\x00\x09" + b + a[:5])
    frames, dropped = split_frames(buf)
    assert frames == [a, b]            # the bogus DLC-9 header is dropped byte by byte, not taken as a frame
    assert dropped == 2 + 6 and bytes(buf) == a[:5]
    buf += a[5:]
    assert split_frames(buf) == ([a], 0)
    bad_tail = bytearray(a[:-1] + b"\x00")
    assert split_frames(bad_tail)[0] == []


def _recv(port: CanPort, timeout_s: float = 2.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        m = port.recv(0.01)
        if m is not None:
            return m
    return None


ECHO = textwrap.dedent("""
    import sys, time
    from ecu_bridge_node.can_io import CanPort
    from ecu_bridge_node.core.codec import Frame
    p = CanPort("serial", sys.argv[1])
    print("ready", flush=True)
    end = time.monotonic() + 30
    n = 0
    while time.monotonic() < end and n < int(sys.argv[2]):
        m = p.recv(0.01)
        if m is not None:
            p.send(Frame("echo", m.arbitration_id + 1, bytes(m.data)))
            n += 1
    p.close()
""")


def test_frames_cross_processes_in_order_and_unchanged(tmp_path):
    link = start_link(tmp_path)
    echo = subprocess.Popen([sys.executable, "-c", ECHO, str(tmp_path / "port1"), "200"], stdout=subprocess.PIPE,
                            text=True)
    try:
        port = CanPort("serial", str(tmp_path / "port0"))
        assert echo.stdout.readline().strip() == "ready"   # frames sent before a port opens are not for it
        for i in range(200):
            data = bytes([(i + j) % 256 for j in range(i % 9)])
            assert port.send(Frame("t", 0x100 + i % 16, data))
            m = _recv(port)
            assert m is not None, f"frame {i} not echoed"
            assert m.arbitration_id == 0x101 + i % 16 and bytes(m.data) == data and not m.is_extended_id
        port.close()
        assert echo.wait(timeout=10) == 0
    finally:
        echo.kill()
        stop(link)


def test_cut_bus_carries_nothing_and_restored_bus_carries_again(tmp_path):
    link = start_link(tmp_path)
    try:
        a, b = CanPort("serial", str(tmp_path / "port0")), CanPort("serial", str(tmp_path / "port1"))
        a.send(Frame("t", 0x200, b"\x01"))
        assert _recv(b) is not None
        os.kill(link.pid, signal.SIGUSR1)
        time.sleep(0.3)
        for _ in range(5):
            a.send(Frame("t", 0x200, b"\x02"))
        assert _recv(b, 0.5) is None
        os.kill(link.pid, signal.SIGUSR2)
        time.sleep(0.3)
        a.send(Frame("t", 0x200, b"\x03"))
        m = _recv(b)
        assert m is not None and bytes(m.data) == b"\x03"
        assert a.up and b.up and a.reconnects == 0        # a cut bus is not a lost adapter
        a.close(), b.close()
    finally:
        stop(link)


def test_port_reconnects_with_backoff_after_the_link_process_is_gone(tmp_path):
    link = start_link(tmp_path)
    a = CanPort("serial", str(tmp_path / "port0"), backoff=Backoff(0.05, 0.4))
    b = CanPort("serial", str(tmp_path / "port1"), backoff=Backoff(0.05, 0.4))
    try:
        a.send(Frame("t", 0x10, b"\x01"))
        assert _recv(b) is not None
        stop(link)                                     # adapter unplugged: every port loses its bus
        for p in (a, b):
            end = time.monotonic() + 5
            while p.up and time.monotonic() < end:
                p.recv(0.01)
                p.send(Frame("t", 0x10, b"\x00"))
            assert not p.up, "the port did not notice the link was gone"
        assert not a.send(Frame("t", 0x10, b"\x02"))   # dropped while down, no exception
        link = start_link(tmp_path)                    # same paths, new pseudo-terminals
        end = time.monotonic() + 5
        while not (a.up and b.up) and time.monotonic() < end:
            a.recv(0.01), b.recv(0.01)
        assert a.up and b.up and a.reconnects >= 1 and b.reconnects >= 1
        a.send(Frame("t", 0x11, b"\x04"))
        m = _recv(b)
        assert m is not None and m.arbitration_id == 0x11 and bytes(m.data) == b"\x04"
    finally:
        a.close(), b.close()
        stop(link)


def _frame_of(i: int) -> Frame:
    return Frame("t", 0x100 + i % 16, bytes([i % 256] * (i % 9)))


def test_a_port_that_stops_reading_loses_whole_frames_not_its_bus(tmp_path):
    """20000 frames (~330 KB) sent while the receiving port reads nothing, as a bridge stalled for a second or
    two: the link holds what the pty takes plus PENDING_CAP_BYTES and drops whole frames beyond. Before, a pty
    write took part of a frame, the reader met a truncated one ("unpack requires a buffer of 4 bytes") and closed
    its bus: one reconnect in the CAN cut-link test of a fresh clone's suite."""
    log = tmp_path / "link.log"
    link = start_link(tmp_path, log=log)
    a, b = CanPort("serial", str(tmp_path / "port0")), CanPort("serial", str(tmp_path / "port1"))
    try:
        for i in range(20000):
            assert a.send(_frame_of(i))
        time.sleep(0.5)
        got, end = [], time.monotonic() + 3
        while time.monotonic() < end:
            m = b.recv(0.01)
            if m is not None:
                got.append((m.arbitration_id, bytes(m.data)))
        assert b.reconnects == 0 and b.malformed == 0 and b.up, (b.reconnects, b.malformed, b.last_error)
        assert 100 < len(got) < 20000, len(got)          # some dropped (the reader was behind), the rest whole
        valid = {(f.frame_id, f.data) for f in map(_frame_of, range(20000))}
        assert all(g in valid for g in got)
        assert got[0] == (0x100, b"")                     # the oldest are kept, the newest dropped
        a.send(Frame("t", 0x7FF, b"\x05"))              # and the bus still carries
        m = _recv(b)
        while m is not None and m.arbitration_id != 0x7FF:
            m = _recv(b)
        assert m is not None and bytes(m.data) == b"\x05"
    finally:
        a.close(), b.close()
        stop(link)
    overflow = int(re.search(r"port overflows (\d+)", log.read_text()).group(1))
    assert overflow + len(got) >= 20000 - 5 and overflow > 0, (overflow, len(got))


def test_a_frame_cut_short_is_malformed_not_a_lost_adapter(tmp_path):
    """Bytes written straight into a pty: a header and 3 bytes of stamp, then a whole frame. The port counts
    one malformed frame, keeps its bus and receives the whole one."""
    master, slave = os.openpty()
    tty.setraw(slave)
    port = CanPort("serial", os.ttyname(slave))
    try:
        os.write(master, bytes([0xAA, 1, 2, 3]))
        assert port.recv(0.01) is None
        assert port.malformed == 1 and port.reconnects == 0 and port.up, port.last_error
        os.write(master, _serial_frame(0x123, b"\x07\x08"))
        m = _recv(port)
        assert m is not None and m.arbitration_id == 0x123 and bytes(m.data) == b"\x07\x08"
    finally:
        port.close()
        os.close(master), os.close(slave)


@pytest.mark.parametrize("suffix, reader", [(".blf", can.BLFReader), (".asc", can.ASCReader)])
def test_traffic_log_reads_back_with_python_can(tmp_path, suffix, reader):
    link = start_link(tmp_path)
    try:
        log = tmp_path / f"a{suffix}"
        a = CanPort("serial", str(tmp_path / "port0"), log_path=str(log))
        b = CanPort("serial", str(tmp_path / "port1"))
        sent = [Frame("t", 0x100 + i, bytes([i] * 8)) for i in range(20)]
        for f in sent:
            a.send(f)
        for i in range(5):
            b.send(Frame("t", 0x300 + i, bytes([i, 1])))
        got = [_recv(a) for _ in range(5)]
        assert all(m is not None for m in got)
        a.close(), b.close()
        msgs = list(reader(str(log)))
        assert len(msgs) == 25
        tx = [m for m in msgs if not m.is_rx]
        rx = [m for m in msgs if m.is_rx]
        assert [(m.arbitration_id, bytes(m.data)) for m in tx] == [(f.frame_id, f.data) for f in sent]
        assert sorted((m.arbitration_id, bytes(m.data)) for m in rx) == [(0x300 + i, bytes([i, 1])) for i in range(5)]
        stamps = [m.timestamp for m in msgs]
        assert stamps == sorted(stamps)
        if suffix == ".blf":     # absolute wall-clock stamps, not the link's (ASC stores them relative to its start)
            assert all(abs(t - time.time()) < 60 for t in stamps)
    finally:
        stop(link)


def _vcan_available() -> str:
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no AF_CAN"
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as exc:
        return f"the kernel has no SocketCAN ({exc})"
    try:
        s.bind(("vcan0",))
    except OSError as exc:
        return f"no vcan0 interface ({exc}; `ip link add dev vcan0 type vcan && ip link set vcan0 up` as root)"
    finally:
        s.close()
    return ""


@pytest.mark.skipif(bool(_vcan_available()), reason=f"socketcan test needs vcan0: {_vcan_available()}")
def test_socketcan_on_vcan_carries_the_bridge_frames():
    a = CanPort("socketcan", "vcan0")
    b = CanPort("socketcan", "vcan0")
    try:
        a.send(Frame("t", 0x101, bytes(8)))
        m = _recv(b)
        assert m is not None and m.arbitration_id == 0x101
    finally:
        a.close(), b.close()


def test_realtime_priority_from_the_environment():
    """AFR_HIL_RT_PRIORITY: unset/0 = normal; not an integer or outside 1..99 = normal, said; a valid one puts
    the process under SCHED_FIFO (checked in a child process: this one keeps its scheduling), or says why not."""
    from afr_hil_common.rt import apply_from_env
    assert apply_from_env({}) == "" and apply_from_env({"AFR_HIL_RT_PRIORITY": "0"}) == ""
    assert "not an integer" in apply_from_env({"AFR_HIL_RT_PRIORITY": "high"})
    assert "outside 1..99" in apply_from_env({"AFR_HIL_RT_PRIORITY": "150"})
    code = ("import os; from afr_hil_common.rt import apply_from_env; r = apply_from_env(); "
            "print(r, os.sched_getscheduler(0) == os.SCHED_FIFO)")
    out = subprocess.run([sys.executable, "-c", code], env=dict(os.environ, AFR_HIL_RT_PRIORITY="5"),
                         capture_output=True, text=True, timeout=30).stdout.strip()
    assert out == "SCHED_FIFO priority 5 True" or ("not permitted" in out and out.endswith("False")), out
