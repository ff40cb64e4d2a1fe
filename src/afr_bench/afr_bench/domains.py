"""Exclusive ROS domain ids for every DDS run of the project (tests, experiments, benchmarks).

``flock`` on ``<lock dir>/<id>.lock`` (default ``/tmp/afr_hil_ros_domains``, ``$AFR_HIL_DOMAIN_LOCK_DIR``) for ids
1..101, so experiment runs, the test suite and parallel sessions on this machine never share a domain. The lock
is released when the holder closes it or dies.
"""
from __future__ import annotations

import fcntl
import itertools
import os
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

DOMAIN_MIN, DOMAIN_MAX = 1, 101           # same range as test/conftest.py (Fast DDS port mapping safe)
_counter = itertools.count()
_lock = threading.Lock()


def lock_dir() -> Path:
    return Path(os.environ.get("AFR_HIL_DOMAIN_LOCK_DIR", "/tmp/afr_hil_ros_domains"))


def acquire() -> tuple[int, int]:
    """(domain id, lock fd): the first free id from a pid-dependent start (parallel runs spread apart)."""
    d = lock_dir()
    d.mkdir(parents=True, exist_ok=True)
    try:
        os.chmod(d, 0o1777)
    except PermissionError:
        pass
    span = DOMAIN_MAX - DOMAIN_MIN + 1
    with _lock:
        start = (os.getpid() * 7 + 13 * next(_counter)) % span
    for i in range(span):
        domain = DOMAIN_MIN + (start + i) % span
        fd = os.open(d / f"{domain}.lock", os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            continue
        return domain, fd
    raise RuntimeError(f"no free ROS domain in {DOMAIN_MIN}..{DOMAIN_MAX} (locks in {d})")


def release(fd: int) -> None:
    try:
        fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


@contextmanager
def domain() -> Iterator[int]:
    """Hold an exclusive ROS domain id for the ``with`` block."""
    dom, fd = acquire()
    try:
        yield dom
    finally:
        release(fd)
