"""Run directories without torch: atomic writes, the run lock, and what a directory holds.

A run directory belongs to one process at a time. `RunLock` is a lock file created atomically
(``O_CREAT | O_EXCL``) that names its owner (pid, host, a random token) and is refreshed by a
heartbeat thread. It is stale when its owner is gone: when its heartbeat is older than
`RunLock.STALE_S` (on any host: a Ray cluster sharing a filesystem, or a pid reused since), or,
on the same host, when the pid no longer exists and the heartbeat has stopped for a minute. A
process started by the lock's owner (a sweep starting a recipe) inherits it through the
``SNAKE_TRL_RUN_LOCK`` environment variable, which holds the owner's token, and beats too, so
a recipe orphaned by a killed sweep keeps its run until it ends.

`run_files` lists what a directory holds of a run; `finished_run` says, from those files alone,
whether the run is done (a valid ``eval.json`` beside its ``last.pt``); `read_scalar` reads what
its logger wrote.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import secrets
import shutil
import socket
import threading
import time
from collections.abc import Iterable
from pathlib import Path

LOCK = "run.lock"
TOKEN_ENV = "SNAKE_TRL_RUN_LOCK"
RUN_FILES = ("config.json", "last.pt", "best.pt", "eval.json", "logs")
"""The files a training run writes; a directory holding any of them holds a run."""


def write_atomic(path, write) -> None:
    """Call ``write(tmp_path)``, then rename the temporary file onto `path`: a kill never leaves
    a half-written file, and a failed write leaves the old one. The temporary file keeps
    `path`'s suffix, for writers that pick the format by it."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


RUN_COPY = ("config.json", "last.pt", "eval.json", "status.json", "log.txt")
"""The files of a run that a copy of it (a chosen seed's ``--best-out``) carries."""


def copy_run(run, out, scores: dict) -> None:
    """The `RUN_COPY` files `run` has, and `scores` as ``scores.json``, as the directory `out`,
    whole: they are written to a fresh directory beside it, which then takes its place. A kill
    or a failure leaves the old copy (or, between the two renames, none), never a mix of two
    runs' files."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp, old = (out.with_name(f".{out.name}.{os.getpid()}.{end}") for end in ("tmp", "old"))
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        for name in RUN_COPY:
            if (Path(run) / name).is_file():
                shutil.copyfile(Path(run) / name, tmp / name)
        (tmp / "scores.json").write_text(json.dumps(scores, indent=2, allow_nan=True) + "\n")
        if out.exists():
            os.replace(out, old)
        os.replace(tmp, out)
        shutil.rmtree(old, ignore_errors=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def write_text_atomic(text: str, path) -> None:
    write_atomic(path, lambda tmp: Path(tmp).write_text(text))


def write_json_atomic(obj, path) -> None:
    write_text_atomic(json.dumps(obj, indent=2, allow_nan=True) + "\n", path)


def write_csv_atomic(rows: list[dict], path) -> None:
    """`rows` as CSV with a header of every key, in first-seen order."""
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=list(dict.fromkeys(k for r in rows for k in r)))
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomic(text.getvalue(), path)


def save_figure(fig, path, dpi: int = 110) -> None:
    """Save a matplotlib figure atomically (format from the suffix) and close it."""
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format=path.suffix[1:]))
    plt.close(fig)


def run_files(directory) -> list[str]:
    """The `RUN_FILES` that `directory` holds."""
    directory = Path(directory)
    return [name for name in RUN_FILES if (directory / name).exists()]


def read_eval(directory) -> dict | None:
    """A run's ``eval.json`` if it is a valid final evaluation, else None."""
    try:
        data = json.loads((Path(directory) / "eval.json").read_text())
    except (OSError, ValueError):
        return None
    ok = isinstance(data, dict) and isinstance(data.get("summary"), dict) and "frames" in data
    return data if ok else None


def read_scalar(directory, metric: str):
    """(step, value) rows, a NumPy array (n, 2), that the run's torchrl logger wrote for
    `metric` (``train/speed_mps``, ``losses/multiplier``...) in a run directory: the CSV
    logger's ``logs/scalars/<metric>.csv``, or the TensorBoard logger's event files in
    ``logs/`` (read with tensorboard's `EventAccumulator`)."""
    import numpy as np

    logs = Path(directory) / "logs"
    path = logs / "scalars" / f"{metric}.csv"
    if path.is_file():
        with path.open() as f:
            return np.array([(float(s), float(v)) for s, v in csv.reader(f)]).reshape(-1, 2)
    if not (Path(directory) / "config.json").is_file():
        raise FileNotFoundError(f"{directory} is not a run directory (it has no config.json)")
    logged = sorted(
        str(p.relative_to(logs / "scalars"))[:-4] for p in logs.glob("scalars/**/*.csv")
    )
    if not logged and any(logs.glob("events.out.tfevents.*")):
        events = _tensorboard_scalars(logs)
        if metric in events:
            return np.array(events[metric], dtype=float).reshape(-1, 2)
        logged = sorted(events)
    raise FileNotFoundError(
        f"run {directory} has logged no {metric!r} (train/* metrics need a finished "
        f"episode); it has: {', '.join(logged) or 'nothing yet'}"
    )


def _tensorboard_scalars(logs: Path) -> dict[str, list[tuple[int, float]]]:
    """Every scalar series in the TensorBoard event files of `logs`, by tag."""
    try:
        from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    except ImportError:
        raise FileNotFoundError(
            f"{logs} holds TensorBoard logs; reading them needs tensorboard "
            '(pip install "snake-trl[tensorboard]")'
        ) from None
    events = EventAccumulator(str(logs), size_guidance={"scalars": 0})  # 0: keep every point
    events.Reload()
    return {
        tag: [(e.step, e.value) for e in events.Scalars(tag)] for tag in events.Tags()["scalars"]
    }


def finished_run(directory) -> bool:
    """Whether the files say the run is done: a valid ``eval.json`` and a non-empty
    ``last.pt``, the evaluation at the budget ``config.json`` records (where it records one):
    a run extended past its budget is not done until its new evaluation is written."""
    last = Path(directory) / "last.pt"
    evaluation = read_eval(directory)
    if evaluation is None or not last.is_file() or last.stat().st_size == 0:
        return False
    budget = recorded_config(directory).get("collector", {}).get("total_frames")
    return budget is None or evaluation["frames"] == budget


def recorded_config(directory) -> dict:
    """A run's ``config.json``, or {} where it is missing or does not parse."""
    try:
        config = json.loads((Path(directory) / "config.json").read_text())
    except (OSError, ValueError):
        return {}
    return config if isinstance(config, dict) else {}


def config_differences(saved: dict, now: dict, may_change: Iterable[str] = ()) -> list[str]:
    """The ``group.field`` settings (leaves of the nested configs) where `saved` and `now`
    differ, but those in `may_change`, sorted."""
    old, new = dict(config_leaves(saved)), dict(config_leaves(now))
    keys = sorted({*old, *new} - set(may_change))
    return [k for k in keys if old.get(k, UNSET) != new.get(k, UNSET)]


UNSET = "(unset)"
"""How `config_differences`' callers show a setting one side lacks."""


def config_leaves(tree: dict, prefix: str = ""):
    """(``group.field``, value) of every leaf of a nested config; an empty group has none."""
    for key, value in tree.items():
        if isinstance(value, dict):
            yield from config_leaves(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


class LockHeld(RuntimeError):
    """The run directory is locked by a live owner; the message names it."""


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
                    raise LockHeld(f"{self.path.parent} is in use by {self.describe(holder)}")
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
        if not self.inherited and (self.holder() or {}).get("token") == self.token:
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
