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


def unseen_attempt(run_dir: Path, earlier: dict | None) -> dict | None:
    """The attempt that finished a run without this sweep seeing it end, timed from its files:
    from its ``log.txt`` start line to its ``eval.json``. None if the last recorded attempt
    already finished it (nothing new ran)."""
    recorded = attempts_of(earlier)
    if recorded and recorded[-1]["status"] == "ok":
        return None
    started, host = None, None
    with contextlib.suppress(OSError):
        lines = (run_dir / "log.txt").read_text(errors="replace").splitlines()
        last = [line for line in lines if line.startswith(STARTED)]
        if last:
            stamp, _, host = last[-1][len(STARTED) :].partition(" on ")
            with contextlib.suppress(ValueError):
                started = float(stamp)
    ended = (run_dir / "eval.json").stat().st_mtime
    seconds = round(ended - started, 1) if started is not None and ended >= started else None
    return {
        "status": "ok",
        "seconds": seconds,
        "host": host or None,
        "note": "finished by a process this sweep did not see end (a killed sweep's orphan); "
        + ("timed from its log and eval.json" if seconds is not None else "its time is unknown"),
    }


def attempts_of(status: dict | None) -> list[dict]:
    """The attempts an earlier ``status.json`` recorded (one, for a file from before attempts
    were listed)."""
    if not status:
        return []
    if isinstance(status.get("attempts"), list):
        return status["attempts"]
    return [{k: status.get(k) for k in ("status", "seconds", "host")}]
