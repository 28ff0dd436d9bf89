"""Run directories without torch: what a directory holds, and whether it is a finished run.

`run_files` lists what a directory holds of a run; `finished_run` says, from those files alone,
whether the run is done (a valid ``eval.json`` beside its ``last.pt``); `read_scalar` reads what
its logger wrote.
"""

from __future__ import annotations

import csv
import filecmp
import json
import math
import os
import shutil
import warnings
from collections.abc import Iterable
from pathlib import Path

from snake_trl.infra.files import torn_archive

RUN_FILES = ("config.json", "last.pt", "best.pt", "eval.json", "logs")
"""The files a training run writes; a directory holding any of them holds a run."""


RUN_COPY = ("config.json", "last.pt", "eval.json", "status.json", "log.txt")
"""The files of a run that a copy of it (a chosen seed's ``--best-out``) carries."""


def not_a_copy(out) -> str | None:
    """Why the directory `out` may not be replaced by a run copy (`copy_run`): it holds
    something no copy holds (a folder, or files without a copy's ``scores.json``: a sweep,
    a study's output, a run); None when it is absent, empty or an earlier copy."""
    out = Path(out)
    if not out.exists():
        return None
    if not out.is_dir():
        return f"{str(out)!r} is a file"
    held = sorted(p.name for p in out.iterdir())
    folders = [name for name in held if (out / name).is_dir()]
    if folders or (held and "scores.json" not in held):
        shown = ", ".join((folders or held)[:3])
        return f"{str(out)!r} holds {shown}, which no earlier run copy does"
    return None


def copy_run(run, out, scores: dict) -> None:
    """The `RUN_COPY` files `run` has, and `scores` as ``scores.json``, as the directory `out`,
    whole: they are written to a fresh directory beside it, which then takes its place. A kill
    or a failure leaves the old copy (or, between the two renames, none), never a mix of two
    runs' files. When `out` already holds the same checkpoint (``last.pt`` byte for byte), the
    other files made from it there (an evaluation's GIFs and plots) are kept."""
    out, run = Path(out), Path(run)
    problem = not_a_copy(out)
    if problem is not None:  # replacing it would delete what it holds
        raise ValueError(f"{problem}; accepted: a new directory, or an earlier run copy")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp, old = (out.with_name(f".{out.name}.{os.getpid()}.{end}") for end in ("tmp", "old"))
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        last, kept = run / "last.pt", out / "last.pt"
        if last.is_file() and kept.is_file() and filecmp.cmp(last, kept, shallow=False):
            for path in out.iterdir():
                if path.is_file() and path.name not in (*RUN_COPY, "scores.json"):
                    shutil.copyfile(path, tmp / path.name)
        for name in RUN_COPY:
            if (run / name).is_file():
                shutil.copyfile(run / name, tmp / name)
        (tmp / "scores.json").write_text(json.dumps(scores, indent=2, allow_nan=True) + "\n")
        if out.exists():
            os.replace(out, old)
        os.replace(tmp, out)
        shutil.rmtree(old, ignore_errors=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def run_files(directory) -> list[str]:
    """The `RUN_FILES` that `directory` holds."""
    directory = Path(directory)
    return [name for name in RUN_FILES if (directory / name).exists()]


def holds_run(directory) -> bool:
    """A training run's directory: its config and a checkpoint, evaluation or logs."""
    held = run_files(directory)
    return "config.json" in held and len(held) > 1


def run_above(directory) -> Path | None:
    """The run directory `directory` lies inside, if any (its files are that run's)."""
    return next((d for d in Path(directory).resolve().parents if holds_run(d)), None)


def run_holding(directory) -> Path | None:
    """The run directory `directory` is or lies inside, if any: where a command's ``--out``
    would mix its files with that run's."""
    directory = Path(directory).resolve()
    return directory if holds_run(directory) else run_above(directory)


def run_below(directory) -> Path | None:
    """A run directory directly under `directory` (a sweep's folder, a run root), if any."""
    try:
        return next((d for d in Path(directory).iterdir() if d.is_dir() and holds_run(d)), None)
    except OSError:  # absent or unreadable: making it reports the reason
        return None


def run_seed(directory) -> int | None:
    """The seed a run directory's name ends with (``<configuration>__s<seed>``), else None."""
    head, sep, seed = Path(directory).name.rpartition("__s")
    return int(seed) if sep and head and seed.isdigit() else None


def finished_seeds(sweep) -> list[Path]:
    """The finished runs (`finished_run`) among a sweep directory's ``*__s<seed>`` folders, in
    seed order then name; a folder of that pattern whose name ends in no seed is left out with
    a warning."""
    runs = []
    for d in Path(sweep).glob("*__s*"):
        if not d.is_dir():
            continue
        if run_seed(d) is None:
            warnings.warn(f"{d} is not a run of a seed (<name>__s<seed>); left out", stacklevel=2)
        elif finished_run(d):
            runs.append(d)
    return sorted(runs, key=lambda d: (run_seed(d), d.name))


def read_eval(directory) -> dict | None:
    """A run's ``eval.json`` if it is a valid final evaluation, else None."""
    try:
        data = json.loads((Path(directory) / "eval.json").read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or not isinstance(data.get("summary"), dict):
        return None
    frames = data.get("frames")
    ok = isinstance(frames, int) and not isinstance(frames, bool) and frames >= 0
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
        rows, bad = [], 0
        with path.open(errors="replace") as f:  # bytes that are not text: a row left out
            for row in csv.reader(f):
                try:
                    step, value = row
                    if not math.isfinite(float(step)):  # no place on the x axis
                        raise ValueError(step)
                    rows.append((float(step), float(value)))
                except ValueError:  # a header, a row cut off mid-write, a stray line
                    bad += 1
        if bad:
            warnings.warn(f"{path}: {bad} row(s) that are not (step, value) left out", stacklevel=2)
        if not rows:
            raise FileNotFoundError(f"{path} holds no (step, value) row of {metric!r}")
        return np.array(rows, dtype=float).reshape(-1, 2)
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
    """Whether the files say the run is done: a valid ``eval.json`` and an intact ``last.pt``
    (a whole zip archive, its CRCs checked), the evaluation at the budget ``config.json``
    records (where it records one): a run extended past its budget is not done until its new
    evaluation is written."""
    last = Path(directory) / "last.pt"
    evaluation = read_eval(directory)
    if evaluation is None or not last.is_file() or torn_archive(last) is not None:
        return False
    collector = recorded_config(directory).get("collector")
    budget = collector.get("total_frames") if isinstance(collector, dict) else None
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
