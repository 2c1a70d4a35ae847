"""Several drivers, one store: who computes which work unit (core layer; files only, no zarr).

Drivers on one or many machines fill one store when each computes only the units it has claimed.
A claim is a file ``OUT.zarr/_claims/unit-<u>.json`` holding its owner: pid, host, token (unique
per driver) and time, written whole under a draft name and hard-linked to its own (the link fails
if the name exists: exactly one creator wins, and no claim is ever seen half-written). The owner
refreshes the file's mtime every ``HEARTBEAT_SECONDS`` while it holds it (the heartbeat), and
removes it once the unit's ``unit_done`` flag is written. A joining driver takes a unit only if it
is pending and unclaimed, and reads ``unit_done`` again after winning the claim (the unit may
have been finished between its first read and the claim).

A claim expires when its owner is gone: on the same host, its pid is not alive (a zombie, killed
but not yet reaped by its parent, counts as gone); on any host, its heartbeat is older than
``STALE_SECONDS``. An expired claim is broken by renaming it to a unique name (one breaker wins the
rename) and checking that the renamed file is the expired claim that was read; then the unit is
claimed the normal way. The first expired claim of a holder a driver meets makes it break all of
that holder's expired claims at once and log one line for them (per unit: debug level).
``scan_claims`` / ``describe_claims`` tell live claims from expired (stale) ones without changing
anything (``sweepengine status``).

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
from collections.abc import Collection, Iterator
from contextlib import contextmanager
from pathlib import Path

from sweepengine.progress import format_duration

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
    """Whether process ``pid`` of this host runs; a zombie (dead, its parent has not reaped it) does not."""
    if pid <= 0:  # never a driver's pid (and os.kill(0, 0) signals the process group)
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # alive, another user's
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:  # ended since, unless there is no /proc (not Linux): then trust kill
        return not Path("/proc/self/stat").exists()
    except OSError:
        return True
    fields = stat.rpartition(")")[2].split()  # after "pid (comm)": the comm may hold spaces
    return not fields or fields[0] not in ("Z", "X", "x")


def _expiry(content: dict, mtime: float, host: str, stale_seconds: float, own_pid: int | None = None) -> str | None:
    """Why a claim (content, file mtime) has expired, "not running" or "no heartbeat"; None if it has not."""
    pid = content.get("pid")
    if content.get("host") == host and isinstance(pid, int) and pid != own_pid and not _pid_alive(pid):
        return "not running"
    if time.time() - mtime > stale_seconds:
        return "no heartbeat"
    return None


def _holder_key(content: dict) -> tuple:
    """Which driver a claim is of: its token (unique per driver), else its pid and host."""
    return (content.get("token"), content.get("pid"), content.get("host"))


def _who(content: dict) -> str:
    pid, host = content.get("pid"), content.get("host")
    return f"pid {pid} on {host}" if pid is not None else "a driver whose claim file is unreadable"


def _ago(seconds: float) -> str:
    """A claim's age ("60 min"); an mtime ahead of this host's clock (another host's) counts as 0."""
    return format_duration(max(0.0, seconds), minute_digits=0)


def _units(n: int, word: str = "unit") -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"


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


def _claim_files(folder: Path) -> Iterator[tuple[int, Path]]:
    """(unit, path) of every claim file ``unit-<u>.json`` in ``folder``, in name order (other names skipped)."""
    for p in sorted(folder.glob("unit-*.json")):
        try:
            yield int(p.stem.split("-")[1]), p
        except ValueError:
            continue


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
        self._taken_over: set[tuple] = set()  # holders whose expired claims this driver broke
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
        return self._expiry(content, mtime) is not None

    def _expiry(self, content: dict, mtime: float) -> str | None:
        return _expiry(content, mtime, self.host, self.stale_seconds, own_pid=self.pid)

    def holder(self, unit: int) -> dict | None:
        """The live owner of ``unit``'s claim (content), or None if unclaimed or expired."""
        claim = _read_claim(self.path(unit))
        return None if claim is None or self.expired(*claim) else claim[0]

    def others_active(self) -> int:
        """How many units other live drivers hold now."""
        n = 0
        for unit, _ in _claim_files(self.folder):
            content = self.holder(unit)
            if content is not None and content.get("token") != self.token:
                n += 1
        return n

    def try_claim(self, unit: int) -> bool:
        """Claim ``unit`` if nobody (alive) holds it; True if this driver holds it now."""
        p = self.path(unit)
        # the claim appears whole or not at all: written beside its name, then hard-linked to it
        # (link fails if the name exists, as O_EXCL would). A driver killed between an O_EXCL
        # create and its write left an empty claim, which has no pid to find dead and so blocked
        # the unit until its heartbeat went stale: a resume then ended with the unit missing.
        draft = p.with_name(f".{p.name}.{self.token}")
        draft.write_text(json.dumps(self.owner | {"unit": int(unit), "time": time.time()}))
        try:
            for _ in range(3):
                try:
                    os.link(draft, p)
                except FileExistsError:
                    if not self._break_if_expired(unit):
                        return False
                    continue
                with self._lock:
                    self.held.add(int(unit))
                return True
            return False
        finally:
            draft.unlink(missing_ok=True)

    def _break_if_expired(self, unit: int) -> bool:
        """Remove ``unit``'s claim if it has expired; True if it may be gone now (claim again).

        The first expired claim of a holder breaks all of that holder's expired claims
        (``_take_over``: one log line); later ones, expired since, are broken one by one.
        """
        p = self.path(unit)
        claim = _read_claim(p)
        if claim is None:
            return True
        why = self._expiry(*claim)
        if why is None:
            return False
        key = _holder_key(claim[0])
        if key not in self._taken_over:
            self._taken_over.add(key)
            self._take_over(key, why, claim[1])
            return True  # if a fresh claim replaced it meanwhile, the next O_EXCL fails and it is read again
        if self._break(p, claim[0]) == "kept":
            return False
        log.debug(f"unit {unit}: claim of {_who(claim[0])} expired ({why}); taking it")
        return True

    def _take_over(self, key: tuple, why: str, mtime: float) -> None:
        """Break every expired claim of the holder ``key``; one log line for them all."""
        n, who = 0, None
        for p in sorted(self.folder.glob("unit-*.json")):
            claim = _read_claim(p)
            if claim is None or _holder_key(claim[0]) != key or self._expiry(*claim) is None:
                continue
            who = _who(claim[0])
            if self._break(p, claim[0]) == "broken":
                n += 1
                log.debug(f"{p.stem}: claim of {who} expired ({why}); taking it")
        if n:
            state = "which is no longer running"
            if why != "not running":
                state = f"whose heartbeat stopped {_ago(time.time() - mtime)} ago"
            log.info(f"taking over {_units(n)} claimed by {who}, {state}")

    def _break(self, p: Path, content: dict) -> str:
        """Break the expired claim ``p`` read as ``content``: "broken" (by this driver), "gone"
        (another driver broke it first) or "kept" (a fresh claim had replaced it: put back)."""
        aside = p.with_name(f"{p.name}.expired-{self.token}")
        try:
            os.rename(p, aside)
        except FileNotFoundError:
            return "gone"
        if _read(aside) == content:
            aside.unlink(missing_ok=True)
            return "broken"
        # we renamed a fresh claim that replaced the expired one meanwhile: put it back
        try:
            os.link(aside, p)
        except FileExistsError:
            pass
        aside.unlink(missing_ok=True)
        return "kept"

    def tidy(self, done: Collection[int]) -> int:
        """Remove what stopped drivers left behind; returns how many files went.

        Expired claims on units already written (``done``: a driver killed between writing a unit
        and releasing it) and draft or set-aside claim files (``try_claim``, ``_break``: each lives
        for milliseconds) older than ``stale_seconds``. Live claims are never touched."""
        n, now, done = 0, time.time(), {int(u) for u in done}
        for unit, p in _claim_files(self.folder):
            claim = _read_claim(p)
            if unit in done and claim is not None and self.expired(*claim) and self._break(p, claim[0]) == "broken":
                n += 1
        for p in [*self.folder.glob(".unit-*.json.*"), *self.folder.glob("unit-*.json.expired-*")]:
            try:
                if now - p.stat().st_mtime > self.stale_seconds:
                    p.unlink()
                    n += 1
            except FileNotFoundError:
                pass
        if n:
            log.debug(f"{self.folder}: removed {n} claim files left by stopped drivers")
        return n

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


def scan_claims(
    store: str | os.PathLike, stale_seconds: float = STALE_SECONDS, skip: Collection[int] = ()
) -> tuple[list[dict], list[dict]]:
    """The claims on the store at ``store``, (live, stale), but those of units in ``skip``; reads only.

    Each is the claim's content with ``unit`` (from the file name), ``age`` (s since its last
    heartbeat) and, if stale, ``expired`` ("not running" or "no heartbeat") added.
    """
    host, live, stale = socket.gethostname(), [], []
    skip = {int(u) for u in skip}
    for unit, p in _claim_files(claims_dir(store)):
        claim = _read_claim(p)
        if claim is None or unit in skip:
            continue
        content, mtime = claim
        why = _expiry(content, mtime, host, stale_seconds)
        entry = content | {"unit": unit, "age": time.time() - mtime}
        if why is None:
            live.append(entry)
        else:
            stale.append(entry | {"expired": why})
    return live, stale


def live_claims(store: str | os.PathLike, stale_seconds: float = STALE_SECONDS) -> list[dict]:
    """The unexpired claims on the store at ``store`` (their contents); reads only."""
    return scan_claims(store, stale_seconds)[0]


def describe_claims(
    store: str | os.PathLike, done: Collection[int] = (), scanned: tuple[list[dict], list[dict]] | None = None
) -> list[str]:
    """Lines for ``sweepengine status``: units being computed now (live claims) and stale claims
    of stopped drivers, not counting units in ``done`` (a claim left on a written unit); reads only.
    ``scanned``: the (live, stale) of ``scan_claims(store, skip=done)`` if already read."""
    live, stale = scanned if scanned is not None else scan_claims(store, skip=done)
    lines = []
    if live:
        drivers = sorted({_who(c) for c in live})
        lines.append(f"being computed now: {len(live)} units by {len(drivers)} driver(s) ({', '.join(drivers)})")
    if stale:
        holders: dict[tuple, list[dict]] = {}
        for c in stale:
            holders.setdefault(_holder_key(c), []).append(c)
        notes = []
        for cs in holders.values():
            c = min(cs, key=lambda c: c["age"])
            why = "no longer running" if c["expired"] == "not running" else f"no heartbeat for {_ago(c['age'])}"
            notes.append(f"{_who(c)}, {why}")
        of = "a stopped driver" if len(holders) == 1 else f"{len(holders)} stopped drivers"
        them = "it" if len(stale) == 1 else "them"
        lines.append(
            f"{_units(len(stale), 'stale claim')} of {of} ({'; '.join(sorted(notes))}): the next run takes {them} over"
        )
    return lines


def read_writes(store: str | os.PathLike) -> list[dict]:
    """The writes log of the store at ``store``: one dict per unit written (empty if none)."""
    p = claims_dir(store) / WRITES_LOG
    if not p.exists():
        return []
    return [json.loads(line) for line in p.read_text().splitlines() if line.strip()]
