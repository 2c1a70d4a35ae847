"""Several drivers, one store: who computes which work unit (core layer; files only, no zarr).

Drivers on one or many machines fill one store when each computes only the units it has claimed.
A claim is a file ``OUT.zarr/_claims/unit-<u>.json`` created with ``O_CREAT | O_EXCL`` (exactly
one creator wins) holding its owner: pid, host, token (unique per driver) and time. The owner
refreshes the file's mtime every ``HEARTBEAT_SECONDS`` while it holds it (the heartbeat), and
removes it once the unit's ``unit_done`` flag is written. A joining driver takes a unit only if it
is pending and unclaimed, and reads ``unit_done`` again after winning the claim (the unit may
have been finished between its first read and the claim).

A claim expires when its owner is gone: on the same host, its pid is not alive; on any host, its
heartbeat is older than ``STALE_SECONDS``. An expired claim is broken by renaming it to a unique
name (one breaker wins the rename) and checking that the renamed file is the expired claim that
was read; then the unit is claimed the normal way.

``store_lock`` serialises the read-modify-write of the small per-unit record arrays
(``unit_done``, ``unit_started``, ``unit_finished``: many units share one chunk) between drivers
(``fcntl.flock``; on NFS, Linux maps it to POSIX locks). ``writes.log`` gets one line per unit
written (unit, pid, host, token, time), appended with ``O_APPEND``: the store's own account of who
wrote what, and how the tests count that no unit was computed twice.
"""

from __future__ import annotations

import fcntl
import json
import logging
import os
import socket
import threading
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

log = logging.getLogger("sweepengine")

CLAIMS_DIR = "_claims"
HEARTBEAT_SECONDS = 10.0
#: a claim whose heartbeat is older than this has expired (any host)
STALE_SECONDS = 120.0
WRITES_LOG = "writes.log"


def claims_dir(store: str | os.PathLike) -> Path:
    return Path(store) / CLAIMS_DIR


@contextmanager
def store_lock(store: str | os.PathLike) -> Iterator[None]:
    """An exclusive lock on the store's per-unit records, between processes (blocking)."""
    folder = claims_dir(store)
    folder.mkdir(exist_ok=True)
    fd = os.open(folder / "lock", os.O_CREAT | os.O_RDWR, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _read(path: Path) -> dict | None:
    """A claim's content, {} if it is being written (empty or torn), None if it is gone."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        return None
    try:
        return json.loads(text)
    except ValueError:
        return {}


def _read_claim(p: Path) -> tuple[dict, float] | None:
    """A claim file's content and mtime, or None if it is gone (or unreadable)."""
    content = _read(p)
    if content is None:
        return None
    try:
        return content, p.stat().st_mtime
    except FileNotFoundError:
        return None


class Claims:
    """This driver's claims on the units of the store at ``store`` (module docstring)."""

    def __init__(
        self,
        store: str | os.PathLike,
        *,
        stale_seconds: float = STALE_SECONDS,
        heartbeat_seconds: float = HEARTBEAT_SECONDS,
    ) -> None:
        self.folder = claims_dir(store)
        self.folder.mkdir(exist_ok=True)
        self.host = socket.gethostname()
        self.pid = os.getpid()
        self.token = uuid.uuid4().hex
        self.stale_seconds = stale_seconds
        self.heartbeat_seconds = heartbeat_seconds
        self.held: set[int] = set()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._beat = threading.Thread(target=self._heartbeat, name="sweepengine-heartbeat", daemon=True)
        self._beat.start()

    @property
    def owner(self) -> dict:
        return {"pid": self.pid, "host": self.host, "token": self.token}

    def path(self, unit: int) -> Path:
        return self.folder / f"unit-{int(unit)}.json"

    def expired(self, content: dict, mtime: float) -> bool:
        """Whether a claim (its content and file mtime) belongs to a driver that is gone."""
        if time.time() - mtime > self.stale_seconds:
            return True
        pid, host = content.get("pid"), content.get("host")
        return host == self.host and isinstance(pid, int) and pid != self.pid and not _pid_alive(pid)

    def holder(self, unit: int) -> dict | None:
        """The live owner of ``unit``'s claim (content), or None if unclaimed or expired."""
        claim = _read_claim(self.path(unit))
        return None if claim is None or self.expired(*claim) else claim[0]

    def others_active(self) -> int:
        """How many units other live drivers hold now."""
        n = 0
        for p in self.folder.glob("unit-*.json"):
            content = self.holder(int(p.stem.split("-")[1]))
            if content is not None and content.get("token") != self.token:
                n += 1
        return n

    def try_claim(self, unit: int) -> bool:
        """Claim ``unit`` if nobody (alive) holds it; True if this driver holds it now."""
        p = self.path(unit)
        for _ in range(3):
            try:
                fd = os.open(p, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                if not self._break_if_expired(unit):
                    return False
                continue
            with os.fdopen(fd, "w") as f:
                json.dump(self.owner | {"unit": int(unit), "time": time.time()}, f)
            with self._lock:
                self.held.add(int(unit))
            return True
        return False

    def _break_if_expired(self, unit: int) -> bool:
        """Remove ``unit``'s claim if it has expired; True if it is gone now (claim again)."""
        p = self.path(unit)
        claim = _read_claim(p)
        if claim is None:
            return True
        if not self.expired(*claim):
            return False
        content = claim[0]
        aside = p.with_name(f"{p.name}.expired-{self.token}")
        try:
            os.rename(p, aside)
        except FileNotFoundError:
            return True  # another driver broke it first
        if _read(aside) == content:
            log.info(f"unit {unit}: claim of pid {content.get('pid')} on {content.get('host')} expired; taking it")
            aside.unlink(missing_ok=True)
            return True
        # we renamed a fresh claim that replaced the expired one meanwhile: put it back
        try:
            os.link(aside, p)
        except FileExistsError:
            pass
        aside.unlink(missing_ok=True)
        return False

    def release(self, unit: int) -> None:
        """Give ``unit`` back (after writing it, or when not computing it after all)."""
        with self._lock:
            self.held.discard(int(unit))
        p = self.path(unit)
        if (_read(p) or {}).get("token") == self.token:
            p.unlink(missing_ok=True)

    def record_write(self, unit: int) -> None:
        """Append ``unit``'s line to the store's writes log."""
        line = json.dumps(self.owner | {"unit": int(unit), "time": time.time()}) + "\n"
        fd = os.open(self.folder / WRITES_LOG, os.O_CREAT | os.O_WRONLY | os.O_APPEND, 0o644)
        try:
            os.write(fd, line.encode())
        finally:
            os.close(fd)

    def _heartbeat(self) -> None:
        while not self._stop.wait(self.heartbeat_seconds):
            with self._lock:
                held = list(self.held)
            for unit in held:
                try:
                    os.utime(self.path(unit))
                except FileNotFoundError:
                    log.warning(f"unit {unit}: this driver's claim disappeared")

    def close(self) -> None:
        """Stop the heartbeat and release every claim still held."""
        self._stop.set()
        with self._lock:
            held = list(self.held)
        for unit in held:
            self.release(unit)

    def __enter__(self) -> Claims:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def live_claims(store: str | os.PathLike, stale_seconds: float = STALE_SECONDS) -> list[dict]:
    """The unexpired claims on the store at ``store`` (their contents); reads only."""
    host, now, out = socket.gethostname(), time.time(), []
    for p in sorted(claims_dir(store).glob("unit-*.json")):
        content = _read(p)
        try:
            mtime = p.stat().st_mtime
        except FileNotFoundError:
            continue
        if content is None or now - mtime > stale_seconds:
            continue
        pid = content.get("pid")
        if content.get("host") == host and isinstance(pid, int) and not _pid_alive(pid):
            continue
        out.append(content)
    return out


def read_writes(store: str | os.PathLike) -> list[dict]:
    """The writes log of the store at ``store``: one dict per unit written (empty if none)."""
    p = claims_dir(store) / WRITES_LOG
    if not p.exists():
        return []
    return [json.loads(line) for line in p.read_text().splitlines() if line.strip()]
