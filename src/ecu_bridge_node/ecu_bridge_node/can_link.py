"""A CAN bus between processes on a machine without SocketCAN (issue 14 item 4): ``afr-bench can-link``.

Each port is a pseudo-terminal; a process attaches with python-can's ``serial`` interface on the port's path
(``DIR/port0``, a symlink to its /dev/pts/N). The link reads python-can's serial framing (0xAA, timestamp[4],
DLC, ID[4], data[DLC], 0xBB) from every port and forwards each complete frame to every *other* port -- a bus, as
SocketCAN delivers a frame to every other socket; bytes that do not form a frame are dropped and counted. Nothing
leaves the host (no network, no multicast).

Signals (the pid is in DIR/pid): SIGUSR1 cuts the bus (frames are dropped: a cable pulled), SIGUSR2 restores it, SIGINT/SIGTERM end it.
On a machine with SocketCAN use ``interface: socketcan, channel: can0`` (or a vcan) instead; nothing else changes.
"""
from __future__ import annotations

import argparse
import os
import select
import signal
import sys
import tty
from pathlib import Path

from .core.argv import own_args
from afr_hil_common.rt import apply_from_env

HEAD, TAIL = 0xAA, 0xBB
MIN_FRAME = 11            # 0xAA + 4 + 1 + 4 + 0 data + 0xBB
# bytes held for a port whose reader is behind (its pty full), like a socket's receive queue; beyond it whole
# frames are dropped -- a pty write that takes part of a frame would hand the reader a truncated one
PENDING_CAP_BYTES = 16384


def split_frames(buf: bytearray) -> tuple[list[bytes], int]:
    """Complete serial frames at the front of ``buf`` (consumed from it) and the number of bytes dropped while
    re-synchronising on 0xAA."""
    frames, dropped = [], 0
    while True:
        i = buf.find(HEAD)
        if i < 0:
            dropped += len(buf)
            buf.clear()
            break
        if i:
            dropped += i
            del buf[:i]
        if len(buf) < 6:
            break
        dlc = buf[5]
        if dlc > 8:
            dropped += 1
            del buf[:1]
            continue
        n = MIN_FRAME + dlc
        if len(buf) < n:
            break
        if buf[n - 1] != TAIL:
            dropped += 1
            del buf[:1]
            continue
        frames.append(bytes(buf[:n]))
        del buf[:n]
    return frames, dropped


class PtyHub:
    def __init__(self, ports: int, directory: str | Path) -> None:
        if ports < 2:
            raise ValueError(f"ports: a bus needs at least 2, got {ports}")
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.masters, self.slaves, self.paths = [], [], []
        for i in range(ports):
            m, s = os.openpty()
            tty.setraw(s)             # no echo, no line discipline: bytes pass unchanged
            os.set_blocking(m, False)
            link = self.dir / f"port{i}"
            if link.is_symlink() or link.exists():
                link.unlink()
            link.symlink_to(os.ttyname(s))
            # the hub keeps the slave end open: a client closing its end does not hang up the master
            self.masters.append(m)
            self.slaves.append(s)
            self.paths.append(str(link))
        self.buffers = [bytearray() for _ in range(ports)]
        self.pending = [bytearray() for _ in range(ports)]   # whole frames not yet taken by the port's pty
        self.cut = False
        self.forwarded = [0] * ports      # frames received from each port and forwarded
        self.dropped_cut = 0
        self.dropped_bytes = 0
        self.overflow = 0                 # frames dropped for a port whose reader is PENDING_CAP_BYTES behind
        self._stop = False

    def pump(self, timeout_s: float = 0.1) -> None:
        behind = [m for m, q in zip(self.masters, self.pending) if q]
        ready, writable, _ = select.select(self.masters, behind, [], timeout_s)
        for m in ready:
            i = self.masters.index(m)
            try:
                chunk = os.read(m, 65536)
            except (BlockingIOError, OSError):
                continue
            self.buffers[i] += chunk
            frames, dropped = split_frames(self.buffers[i])
            self.dropped_bytes += dropped
            for f in frames:
                if self.cut:
                    self.dropped_cut += 1
                    continue
                self.forwarded[i] += 1
                for j, q in enumerate(self.pending):
                    if j == i:
                        continue
                    if len(q) + len(f) > PENDING_CAP_BYTES:
                        self.overflow += 1
                    else:
                        q += f
        for j, q in enumerate(self.pending):
            if q and (self.masters[j] in writable or self.masters[j] not in behind):
                self._flush(j)

    def _flush(self, j: int) -> None:
        """Write what the port's pty takes now; a remainder (part of a frame) waits for the next pump."""
        q = self.pending[j]
        try:
            n = os.write(self.masters[j], q)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:              # the pty is gone (closing): nothing will read it
            q.clear()
            return
        del q[:n]

    def run(self) -> None:
        while not self._stop:
            self.pump()

    def stop(self, *_a) -> None:
        self._stop = True

    def close(self) -> None:
        for fd in self.masters + self.slaves:
            try:
                os.close(fd)
            except OSError:
                pass
        for p in self.paths:
            try:
                os.unlink(p)
            except OSError:
                pass
        for name in ("ready", "pid"):
            try:
                (self.dir / name).unlink()
            except OSError:
                pass

    def summary(self) -> str:
        return (f"frames forwarded per port {self.forwarded}, dropped while cut {self.dropped_cut}, "
                f"garbage bytes {self.dropped_bytes}, port overflows {self.overflow}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="afr-bench can-link", description=__doc__.split("\n\n")[0])
    ap.add_argument("--dir", required=True, help="directory for the port symlinks (DIR/port0 ...) and DIR/ready")
    ap.add_argument("--ports", type=int, default=2, help="number of ports (attached processes), >= 2")
    a = ap.parse_args(own_args(argv))
    rt = apply_from_env()
    if rt:
        print(f"can-link: scheduling: {rt}", flush=True)
    try:
        hub = PtyHub(a.ports, a.dir)
    except (ValueError, OSError) as exc:
        print(f"can-link: {exc}", file=sys.stderr)
        return 2
    signal.signal(signal.SIGTERM, hub.stop)
    signal.signal(signal.SIGINT, hub.stop)

    def set_cut(value: bool):
        def handler(*_a):
            hub.cut = value
            print(f"can-link: bus {'cut' if value else 'restored'}", flush=True)
        return handler

    signal.signal(signal.SIGUSR1, set_cut(True))
    signal.signal(signal.SIGUSR2, set_cut(False))
    (Path(a.dir) / "pid").write_text(f"{os.getpid()}\n")     # for tools that cut the bus (SIGUSR1/SIGUSR2)
    (Path(a.dir) / "ready").write_text("\n".join(hub.paths) + "\n")
    print("can-link: ready " + " ".join(hub.paths), flush=True)
    try:
        hub.run()
    finally:
        print("can-link: " + hub.summary(), flush=True)
        hub.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
