"""A sweep run's ``status.json``: how each attempt at the run ended and how long it took."""

from __future__ import annotations

import contextlib
import json
from pathlib import Path

STATUS = "status.json"


def read_status(run_dir: Path) -> dict | None:
    """The run's ``status.json``, or None if it is missing or does not parse."""
    try:
        status = json.loads((Path(run_dir) / STATUS).read_text())
    except (OSError, ValueError):
        return None
    return status if isinstance(status, dict) and "status" in status else None


STARTED = "# attempt started at "
"""The line `run_one` writes to a run's ``log.txt`` as it starts a recipe: the epoch seconds and
the host, so an attempt that ends unseen (a killed sweep's orphan) can be timed after the fact."""


def last_start(run_dir: Path) -> tuple[float | None, str | None]:
    """The epoch seconds and host of the last attempt ``log.txt`` says started, or Nones."""
    with contextlib.suppress(OSError, ValueError):
        lines = (run_dir / "log.txt").read_text(errors="replace").splitlines()
        last = [line for line in lines if line.startswith(STARTED)]
        if last:
            stamp, _, host = last[-1][len(STARTED) :].partition(" on ")
            return round(float(stamp), 1), host or None
    return None, None


def unseen_attempt(run_dir: Path, earlier: dict | None) -> dict | None:
    """The attempt that finished a run without this sweep seeing it end, timed from its files:
    from its ``log.txt`` start line to its ``eval.json``. None if that attempt is recorded
    already (each recorded attempt keeps its start), or, for attempts recorded without their
    start, if the last of them finished the run."""
    recorded = attempts_of(earlier)
    started, host = last_start(run_dir)
    if any("started" in a for a in recorded):
        if started is None or any(a.get("started") == started for a in recorded):
            return None
    elif recorded and recorded[-1]["status"] == "ok":
        return None
    ended = (run_dir / "eval.json").stat().st_mtime
    seconds = round(ended - started, 1) if started is not None and ended >= started else None
    return {
        "status": "ok",
        "seconds": seconds,
        "host": host,
        "started": started,
        "note": "finished by a process this sweep did not see end (a killed sweep's orphan); "
        + ("timed from its log and eval.json" if seconds is not None else "its time is unknown"),
    }


def attempts_of(status: dict | None) -> list[dict]:
    """The attempts an earlier ``status.json`` recorded (one, for a file from before attempts
    were listed)."""
    if not status:
        return []
    if isinstance(status.get("attempts"), list):  # entries that are not attempts are dropped
        return [_attempt(a) for a in status["attempts"] if isinstance(a, dict) and "status" in a]
    return [_attempt(status)]


def _attempt(entry: dict) -> dict:
    """An attempt with its ``status``, ``seconds`` (a number, or None where unknown) and
    ``host``, and whatever else it recorded."""
    seconds = entry.get("seconds")
    number = isinstance(seconds, (int, float)) and not isinstance(seconds, bool)
    return {**entry, "seconds": seconds if number else None, "host": entry.get("host")}
