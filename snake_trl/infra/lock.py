"""The run lock: a run directory belongs to one process at a time.

`RunLock` is a lock file created atomically (``O_CREAT | O_EXCL``) that names its owner (pid,
host, a random token) and is refreshed by a heartbeat thread. It is stale when its owner is
gone: when its heartbeat is older than `RunLock.STALE_S` (on any host: a Ray cluster sharing a
filesystem, or a pid reused since), or, on the same host, when the pid no longer exists and the
heartbeat has stopped for a minute. A process started by the lock's owner (a sweep starting a
recipe) inherits it through the ``SNAKE_TRL_RUN_LOCK`` environment variable, which holds the
owner's token, and beats too, so a recipe orphaned by a killed sweep keeps its run until it
ends.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import socket
import threading
import time
from pathlib import Path

from snake_trl.errors import LockHeld

LOCK = "run.lock"


TOKEN_ENV = "SNAKE_TRL_RUN_LOCK"


class RunLock:
    """An exclusive lock on a run directory (see the module docstring).

    ``with RunLock(dir):`` acquires it (raising `LockHeld` if a live owner holds it, taking over
    a stale one) and releases it on exit. The owner's environment gets ``SNAKE_TRL_RUN_LOCK``
    so that `child_env` hands the lock down to a subprocess.
    """

    HEARTBEAT_S = 20.0
    STALE_S = 300.0

    def __init__(self, directory):
        self.path = Path(directory) / LOCK
        self.token = None
        self.inherited = False
        self._stop = threading.Event()

    # -- reading ----------------------------------------------------------------------------
    def _read(self) -> tuple[str | None, dict]:
        """The lock file's text (None if absent) and its record ({} if unreadable)."""
        try:
            text = self.path.read_text()
        except FileNotFoundError:
            return None, {}
        except IsADirectoryError:  # nothing can hold it, nor can it be broken like a file
            raise LockHeld(
                f"{self.path} is a directory, not a lock; accepted: remove it, or run elsewhere"
            ) from None
        except OSError:
            return "", {}
        try:
            data = json.loads(text)
        except ValueError:
            return text, {}
        return text, data if isinstance(data, dict) else {}

    def holder(self) -> dict | None:
        """The lock file's record, {} if it is unreadable, None if there is no lock."""
        text, data = self._read()
        return None if text is None else data

    def is_stale(self, holder: dict) -> bool:
        """No heartbeat for `STALE_S` (whatever the pid: it may have been reused), or, on this
        host, a dead owner whose heartbeat has stopped (an inheriting child beats too, so a
        recipe orphaned by a killed sweep still holds its run)."""
        try:
            age = time.time() - self.path.stat().st_mtime
        except FileNotFoundError:
            return True
        if age > self.STALE_S:
            return True
        pid = holder.get("pid")
        same_host = holder.get("host") == socket.gethostname() and isinstance(pid, int)
        return same_host and not _pid_alive(pid) and age > 3 * self.HEARTBEAT_S

    def held(self) -> bool:
        """Whether the lock file still carries this owner's token (not deleted, not taken)."""
        return self.token is not None and (self.holder() or {}).get("token") == self.token

    @staticmethod
    def describe(holder: dict) -> str:
        since = holder.get("since")
        when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(since)) if since else "?"
        return f"pid {holder.get('pid', '?')} on host {holder.get('host', '?')} since {when}"

    # -- acquiring --------------------------------------------------------------------------
    def acquire(self) -> RunLock:
        inherited = os.environ.get(TOKEN_ENV)
        for _ in range(5):
            text, holder = self._read()
            if text is not None:
                if inherited and holder.get("token") == inherited:
                    self.token, self.inherited = inherited, True
                    self._start_beating()
                    return self
                # a lock is made whole at once (`_create`), so one that does not parse is
                # corrupt, not half-written: it is broken like a stale one
                corrupt = bool(text) and not holder
                if not corrupt and not self.is_stale(holder):
                    raise LockHeld(
                        f"{self.path.parent} is in use by {self.describe(holder)} (a lock "
                        f"whose heartbeat stops is free {3 * self.HEARTBEAT_S:.0f} s later on "
                        f"its own host, {self.STALE_S:.0f} s later from any other)"
                    )
                self._break(text)
                continue
            token = secrets.token_hex(8)
            record = {"pid": os.getpid(), "host": socket.gethostname(), "since": time.time()}
            if not self._create(json.dumps({**record, "token": token})):
                continue  # someone was quicker: look again
            self.token, self.inherited = token, False
            self._start_beating()
            return self
        raise LockHeld(f"{self.path} keeps changing hands; try again")

    def _create(self, text: str) -> bool:
        """Make the lock file with its whole record at once: written to a private file, then
        hard-linked into place, which fails if a lock exists. False if one does."""
        tmp = self.path.with_name(f".{LOCK}.{secrets.token_hex(4)}.tmp")
        tmp.write_text(text)
        try:
            os.link(tmp, self.path)
            return True
        except FileExistsError:
            return False
        except OSError:  # a filesystem without hard links: an exclusive create instead
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                return False
            with os.fdopen(fd, "w") as f:
                f.write(text)
            return True
        finally:
            tmp.unlink()

    def _break(self, judged: str):
        """Move the lock judged stale aside; if what moved is not what was judged (someone
        took the lock in between), put it back."""
        aside = self.path.with_name(f".{LOCK}.stale.{secrets.token_hex(4)}")
        try:
            os.rename(self.path, aside)
        except FileNotFoundError:
            return
        try:
            moved = aside.read_text()
        except OSError:
            moved = None
        if moved != judged:  # a fresh lock: restore it, unless yet another one is in place
            try:
                os.link(aside, self.path)
            except FileExistsError:
                pass
            except OSError:
                if not self.path.exists():
                    os.rename(aside, self.path)
                    return
        aside.unlink()

    def _start_beating(self):
        self._stop = threading.Event()
        threading.Thread(target=self._beat, args=(self._stop,), daemon=True).start()

    def _beat(self, stop: threading.Event):
        while not stop.wait(self.HEARTBEAT_S):
            with contextlib.suppress(OSError):
                os.utime(self.path)

    def release(self):
        if self.token is None:
            return
        self._stop.set()
        if not self.inherited and self.held():
            with contextlib.suppress(FileNotFoundError):
                self.path.unlink()
        self.token = None

    def child_env(self) -> dict:
        """The environment for a subprocess that works in this run directory as the owner."""
        return {**os.environ, TOKEN_ENV: self.token}

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc):
        self.release()


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
