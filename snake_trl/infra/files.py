"""Atomic writes: a kill never leaves a half-written file, and a failed write leaves the old one;
and the JSON-lines journals that searches append to and resume from."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import re
import tempfile
import zipfile
from pathlib import Path


def write_atomic(path, write) -> None:
    """Call ``write(tmp_path)``, then rename the temporary file onto `path`: a kill never leaves
    a half-written file, and a failed write leaves the old one. The temporary file keeps
    `path`'s suffix, for writers that pick the format by it."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    except OSError as err:  # a full disk, a read-only folder: named by the file meant
        raise OSError(err.errno, err.strerror or str(err), str(path)) from None
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def file_in_the_way(path) -> Path | None:
    """The file, if any, that stands where `path` needs a folder: one of its parents that
    exists and is not a directory (no folder can be made below it)."""
    return next((p for p in Path(path).parents if p.exists() and not p.is_dir()), None)


def cannot_write(path) -> str | None:
    """Why a file could not be written at `path` (no folder, or one this process cannot write
    to, a read-only disk as much as its permissions), found by making and removing a temporary
    file there; None if it can be. For a command that writes `path` only after a long job."""
    folder = Path(path).parent
    if not folder.is_dir():
        return f"no folder {str(folder)!r} to write to"
    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=f".{Path(path).name}."):
            return None
    except OSError as err:
        return f"the folder {str(folder)!r} cannot be written to ({err.strerror or err})"


def file_name(name: str) -> str:
    """`name` (a checkpoint's label, say) as one file name that stays in its folder: every
    character but letters, digits, ``.``, ``_`` and ``-`` becomes ``_``, and leading dots
    go ("../../x" is "_.._x"; an empty result is "_"); at most 100 characters are kept."""
    return re.sub(r"[^\w.-]", "_", str(name), flags=re.ASCII).lstrip(".")[:100] or "_"


def write_bytes_atomic(data: bytes, path) -> None:
    """`data` written atomically: a writer that serializes to memory first (a checkpoint, a
    GIF) then fails only as the file system does, with an `OSError` naming `path`."""
    write_atomic(path, lambda tmp: Path(tmp).write_bytes(data))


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


def _generation_and_index(rec: dict) -> tuple:
    return rec["generation"], rec["index"]


def read_journal(path: Path, key=_generation_and_index) -> dict[tuple, dict]:
    """The evaluations of a search journal by ``key(record)`` (its generation and index); a torn
    last line (a kill mid-write) is dropped."""
    records = {}
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                rec = json.loads(line)
                records[key(rec)] = rec
            except (json.JSONDecodeError, KeyError, TypeError):
                continue
    return records


def append_journal(path: Path, record: dict) -> None:
    """Append `record` to the JSONL journal `path` as one line, synced to disk; after a torn
    last line (a kill mid-write) it starts a line of its own, so the torn one stays apart and
    `read_journal` drops it alone."""
    with path.open("a+b") as f:
        torn = False
        if f.seek(0, os.SEEK_END) > 0:
            f.seek(-1, os.SEEK_END)
            torn = f.read(1) != b"\n"
        f.write(b"\n" * torn + (json.dumps(record) + "\n").encode())
        f.flush()
        os.fsync(f.fileno())


def machine() -> dict:
    """Where a result was computed: CPU model and a digest of its instruction-set flags (a
    virtual machine may show one model name over different hosts), cores, and the versions of
    torch (with its threads), numpy and pybullet. A learned policy's episode replays bit for
    bit on one machine, not across them (``recipes/replay_check.py`` measures how far it
    moves), so every cache of episodes records it."""
    import hashlib
    import platform
    from importlib import metadata

    import numpy
    import torch

    info: dict[str, str] = {}  # the first CPU's lines of /proc/cpuinfo
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            name, _, value = line.partition(":")
            info.setdefault(name.strip(), value.strip())
    return {
        "cpu": info.get("model name") or platform.processor() or platform.machine(),
        "cpu_flags": hashlib.sha256(info.get("flags", "").encode()).hexdigest()[:8],
        "cores": os.cpu_count(),
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "numpy": numpy.__version__,
        "pybullet": metadata.version("pybullet"),
    }


def read_json_object(path) -> dict | None:
    """The JSON object in `path`, or None where the file is missing, torn (a kill or a full
    disk mid-write) or not an object: what every cache and result file is read with, so that
    one that does not parse is made again, never a traceback."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def cached_json(path, key: dict, compute, field: str):
    """``field`` of the JSON file `path` if it was written for `key`, else ``compute()``,
    written there as ``{"key": key, "made_on": [machine()], field: value}``. A cache that does
    not parse is recomputed: it is a cache."""
    path = Path(path)
    data = read_json_object(path)
    if data is not None and data.get("key") == key and field in data:
        return data[field]
    value = compute()
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic({"key": key, "made_on": [machine()], field: value}, path)
    return value


def torn_archive(path) -> str | None:
    """What fails in the zip archive `path` (torch's checkpoint format): the member whose CRC
    check fails, or that it is no whole archive (a truncated file); None if it is intact."""
    if not zipfile.is_zipfile(path):
        return "the file is no whole zip archive (truncated?)"
    with zipfile.ZipFile(path) as archive:
        try:
            return archive.testzip()
        except (zipfile.BadZipFile, OSError, EOFError) as err:
            return f"the archive ({err})"
