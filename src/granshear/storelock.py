"""Write lock of a granshear store: one writing process at a time.

A lock file ``<store>.lock`` next to the store is held with ``flock`` (exclusive) by the process
that writes. The lock is taken for every write transaction and *kept* while the process has a
run open for writing (from `Store.create_run` / the first log append of an incomplete run until
`Store.finish_run` or `Store.close`), so:

- a second process that tries to write while a run is being written gets `StoreLockedError`
  at once, naming the holder (pid, host, runs, since);
- a second process whose write meets a short transaction of another (a packing being stored)
  waits for it (at most ``WAIT_S`` seconds), then writes on top of the committed file: every
  transaction copies the *current* file under the lock, so no committed update is lost;
- the kernel drops the lock when the holder dies (SIGKILL included): a killed run is resumed by
  the next command without any stale-lock cleanup (the file a killed holder leaves is reused).

Within one process the lock is shared by every `Store` of the same path (a registry keyed by
the real path; threads are serialised by a per-path RLock). A forked child does not inherit it
(the holder records its pid). The holder removes the lock file when it lets go (safe: a lock
taken on a removed file is taken again on the current one).
"""
from __future__ import annotations

import atexit
import contextlib
import datetime
import fcntl
import json
import os
import socket
import sys
import threading
import time
from pathlib import Path

__all__ = ["StoreError", "StoreLockedError", "holding", "open_session", "close_session", "release", "lock_path",
           "writer"]

#: seconds a writer waits for another process's *short* transaction before giving up
WAIT_S = 30.0


class StoreError(Exception):
    """Base of the store's own errors (the CLI reports them without a traceback)."""


class StoreLockedError(StoreError):
    """Another process holds the store's write lock."""


def lock_path(store_path: Path) -> Path:
    return store_path.with_name(store_path.name + ".lock")


class _Holder:
    def __init__(self, path: Path):
        self.path = path
        self.fd = None
        self.pid = None
        self.depth = 0
        self.runs: set = set()
        self.checked = False  # the integrity check ran when this process took the lock
        self.tlock = threading.RLock()


_REG: dict = {}
_REG_LOCK = threading.Lock()


def _holder(store_path: Path) -> _Holder:
    key = os.path.realpath(store_path)
    with _REG_LOCK:
        h = _REG.get(key)
        if h is None:
            h = _REG[key] = _Holder(Path(store_path))
        return h


def _info(h: _Holder) -> str:
    return json.dumps(dict(pid=os.getpid(), host=socket.gethostname(), runs=sorted(h.runs),
                           since=time.strftime("%Y-%m-%dT%H:%M:%S%z"), command=" ".join(sys.argv)[:200]))


def _write_info(h: _Holder):
    os.ftruncate(h.fd, 0)
    os.pwrite(h.fd, _info(h).encode(), 0)


def _read_info(path: Path) -> dict:
    try:
        return json.loads(lock_path(path).read_text() or "{}")
    except (OSError, ValueError):
        return {}


def writer(store_path: Path) -> dict:
    """Who writes ``store_path`` now, read-only (no lock is taken, nothing is written): {} when
    no lock file is there (no writer, or one that let go), else the lock file's record (``pid``,
    ``host``, ``runs``, ``since``, ``command``) and ``alive``: True when that process still runs
    on this host (and started before its record was written, so a reused pid does not count),
    False when it has ended (a killed writer leaves its record: the kernel dropped its lock, and
    the next writer takes it), None when it ran on another host (cannot be told from here)."""
    info = _read_info(Path(store_path))
    if not info:
        return {}
    info = dict(info, alive=None)
    if info.get("host") != socket.gethostname():
        return info
    import psutil

    try:
        started = psutil.Process(int(info["pid"])).create_time()
    except (KeyError, TypeError, ValueError, psutil.NoSuchProcess):
        return dict(info, alive=False)
    except psutil.AccessDenied:
        return dict(info, alive=True)
    try:
        since = datetime.datetime.strptime(info["since"], "%Y-%m-%dT%H:%M:%S%z").timestamp()
    except (KeyError, TypeError, ValueError):
        return dict(info, alive=True)
    # (the record is written by the process itself once it holds the lock, so it started earlier;
    # `since` has whole seconds)
    return dict(info, alive=started <= since + 1.0)


def _describe(info: dict) -> str:
    if not info:
        return "another process"
    runs = f" writing run(s) {info['runs']}" if info.get("runs") else ""
    return f"process {info.get('pid')} on {info.get('host')}{runs} since {info.get('since')} ({info.get('command')!r})"


def _acquire(h: _Holder, wait: float):
    if h.fd is not None and h.pid == os.getpid():
        return False
    if h.fd is not None:  # inherited by a forked child: the parent's, not ours (never unlock it)
        with contextlib.suppress(OSError):
            os.close(h.fd)
    h.fd, h.pid, h.runs, h.checked = None, None, set(), False
    lp = lock_path(h.path)
    t0 = time.monotonic()
    while True:
        fd = os.open(lp, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            info = _read_info(h.path)
            if info.get("runs") or time.monotonic() - t0 > wait:
                raise StoreLockedError(
                    f"{h.path} is locked for writing by {_describe(info)}; wait for it to finish or write "
                    f"to another store (the lock is {lp}; it is released when that process ends)") from None
            time.sleep(0.05)
            continue
        # NOTE: the holder removes the lock file when it lets go; a lock taken on a file that was
        # removed meanwhile locks nothing: take it again on the current file
        try:
            same = os.fstat(fd).st_ino == os.stat(lp).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    h.fd, h.pid = fd, os.getpid()
    _write_info(h)
    return True


def _release(h: _Holder):
    if h.fd is None or h.pid != os.getpid():
        return
    with contextlib.suppress(OSError):
        os.unlink(lock_path(h.path))  # (while still holding it: see _acquire)
    fcntl.flock(h.fd, fcntl.LOCK_UN)
    os.close(h.fd)
    h.fd, h.pid, h.checked = None, None, False


@contextlib.contextmanager
def holding(store_path: Path, wait: float = WAIT_S):
    """Hold the write lock of ``store_path`` for the block (re-entrant in one process).
    Yields ``(holder, fresh)``: ``fresh`` is True when this call took the lock from no one."""
    h = _holder(store_path)
    with h.tlock:
        fresh = _acquire(h, wait)
        h.depth += 1
        try:
            yield h, fresh
        finally:
            h.depth -= 1
            if h.depth == 0 and not h.runs:
                _release(h)


def open_session(store_path: Path, run: str):
    """Keep the lock while run ``run`` is being written (call inside `holding`)."""
    h = _holder(store_path)
    if run not in h.runs:
        h.runs.add(run)
        _write_info(h)


def close_session(store_path: Path, run: str):
    """Run ``run`` is finished; the lock goes when no run is open and no transaction runs."""
    h = _holder(store_path)
    with h.tlock:
        h.runs.discard(run)
        if h.fd is not None and h.pid == os.getpid():
            if h.depth == 0 and not h.runs:
                _release(h)
            elif h.depth:
                _write_info(h)


@atexit.register
def _release_all():
    """At a normal exit, give every held lock up (and remove its file)."""
    for h in list(_REG.values()):
        with contextlib.suppress(Exception):
            _release(h)


def release(store_path: Path):
    """Give the lock up now (`Store.close`): runs left open can be resumed by anyone."""
    h = _holder(store_path)
    with h.tlock:
        h.runs.clear()
        if h.depth == 0:
            _release(h)
