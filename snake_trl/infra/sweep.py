"""Sweeps: a grid of recipe x preset x joint count x seed, each run its own process.

`snake_trl.infra.grid.expand_grid` turns the axes into `RunSpec` s; `run_sweep` runs the ones
not yet finished, on a local pool (one thread per slot, each waiting on its run's subprocess)
or as Ray tasks, and records how each run ended in its directory's ``status.json``:

- ``{"status": "ok", ...}``: the recipe exited 0, and its files show a finished run (`done`: a
  valid ``eval.json`` at its budget beside ``last.pt``, and the settings the sweep asks for);
  a re-run skips it while its files still say so. A run whose files show it finished is never
  retrained, even if its ``status.json`` is lost or corrupt (``recovered`` says so); one that
  says ok but lost its evaluation, or was made with other settings, is resumed.
- ``{"status": "failed", "error": ...}``: the exit code and the last lines of its stderr. A
  re-run tries it again. A run that was killed part-way leaves ``last.pt`` and no status: the
  re-run resumes it from that checkpoint.
- ``{"status": "stopped", ...}``: the local sweep was asked to stop (SIGTERM to its process,
  as ``kill`` sends; or Ctrl-C) and the run checkpointed and exited. A re-run resumes it.
- ``busy`` (returned, never written): another process holds the run's `RunLock` (another sweep,
  here or on another node of a Ray cluster sharing the filesystem); this sweep leaves it alone.

Every attempt is listed in ``status.json`` with its seconds, so a run resumed after a stop
counts the compute of each attempt.

Every run's stdout and stderr go to ``log.txt`` in its directory. This module imports neither
torch nor torchrl.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import asdict
from pathlib import Path

import tqdm

from snake_trl.errors import LockHeld
from snake_trl.infra.files import write_json_atomic
from snake_trl.infra.grid import RunSpec
from snake_trl.infra.lock import RunLock
from snake_trl.infra.rundir import config_differences, finished_run, recorded_config, run_files
from snake_trl.infra.status import (
    STARTED,
    STATUS,
    attempts_of,
    last_start,
    read_status,
    unseen_attempt,
)

ERROR_LINES = 20
_CHILDREN: set[subprocess.Popen] = set()
"""The recipe processes the local pool's threads are waiting on, for a stop to reach."""
_CHILDREN_LOCK = threading.Lock()
_STOPPING = threading.Event()


def run_one(
    spec: dict, command: list[str], run_dir: str, cwd: str, expected: dict | None = None
) -> dict:
    """Run one recipe process to its end and record how it ended; never raises.

    `spec` is a `RunSpec` as a dict (it travels to Ray workers as plain data). The run
    directory's `RunLock` is held throughout and handed down to the recipe: a run that another
    process holds is left alone (status ``busy``, nothing written). Under the lock, a run whose
    files say it finished (`done`: a valid ``eval.json`` at its budget beside ``last.pt``, and a
    ``config.json`` with the `expected` settings) is recorded ok and never retrained, whatever
    its ``status.json`` says; any other run with a ``last.pt`` is resumed from it (the recipe
    extends a run to a larger budget and refuses other changes in one line); the files of a
    run killed before its first checkpoint are moved to ``abandoned/`` and the run starts
    again. ``status.json`` lists every attempt (``attempts``: status, seconds, host) and their
    sum (``total_seconds``): the compute a run took, however many times it was resumed.
    """
    run_dir = Path(run_dir)
    start = time.time()
    lock = RunLock(run_dir)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        lock.acquire()
    except LockHeld as err:
        return {"status": "busy", "error": f"skipped: {err}", "spec": spec}
    except OSError as err:
        return {"status": "failed", "error": f"cannot use {run_dir}: {err}", "spec": spec}
    try:
        earlier = read_status(run_dir)
        status = _run_locked(lock, command, run_dir, cwd, expected)
        if status.pop("launched"):
            seconds = round(time.time() - start, 1)
            attempt = {"status": status["status"], "seconds": seconds, "host": os.uname().nodename}
            attempt["started"] = last_start(run_dir)[0]
        else:  # its files say it finished: an attempt this sweep did not see end, or none
            attempt = unseen_attempt(run_dir, earlier)
        attempts = [*attempts_of(earlier), *([attempt] if attempt else [])]
        status.update(
            spec=spec,
            seconds=attempts[-1]["seconds"] if attempts else None,
            host=attempts[-1]["host"] if attempts else None,
            attempts=attempts,
            total_seconds=round(sum(a["seconds"] or 0 for a in attempts), 1),
        )
        write_json_atomic(status, run_dir / STATUS)
    except Exception:  # recording failed (a full disk, a vanished directory): say so
        status = {"status": "failed", "error": traceback.format_exc(limit=3), "spec": spec}
    finally:
        lock.release()
    return status


SWEEP_MAY_CHANGE = ("resume", "logger.run_dir", "logger.progress_bar")


def done(run_dir: Path, expected: dict | None = None) -> bool:
    """Whether the run's files say it is finished (`finished_run`) with the `expected`
    settings (its resolved config; None: any), the budget included."""
    if not finished_run(run_dir):
        return False
    saved = recorded_config(run_dir)
    return expected is None or not config_differences(saved, expected, SWEEP_MAY_CHANGE)


def _run_locked(
    lock: RunLock, command: list[str], run_dir: Path, cwd: str, expected: dict | None
) -> dict:
    note = {}
    if (run_dir / STATUS).exists() and read_status(run_dir) is None:
        note["recovered"] = f"{STATUS} was unreadable; the run's own files decided"
    if done(run_dir, expected):
        return {"status": "ok", "returncode": None, "launched": False, **note}
    args = list(command)
    if (run_dir / "last.pt").is_file():
        args.append(f"resume={run_dir / 'last.pt'}")
    elif run_files(run_dir):
        aside = run_dir / "abandoned" / time.strftime("%Y%m%d-%H%M%S")
        aside.mkdir(parents=True)
        for name in run_files(run_dir):
            os.replace(run_dir / name, aside / name)
        note["abandoned"] = f"the files of an attempt without a checkpoint moved to {aside}"
    try:
        with (run_dir / "log.txt").open("a") as log:
            log.write(f"{STARTED}{time.time():.1f} on {os.uname().nodename}\n")
            log.write(f"$ {' '.join(args)}\n")
            log.flush()
            proc = subprocess.Popen(
                args, cwd=cwd, stdout=log, stderr=subprocess.PIPE, text=True, env=lock.child_env()
            )
            with _CHILDREN_LOCK:
                _CHILDREN.add(proc)
            if _STOPPING.is_set():  # the stop came while this run was starting
                proc.terminate()
            try:
                _, stderr = proc.communicate()
            finally:
                with _CHILDREN_LOCK:
                    _CHILDREN.discard(proc)
            log.write(stderr)
    except Exception:  # the run could not even start: record that, like any failure
        error = traceback.format_exc(limit=3)
        return {"status": "failed", "error": error, "returncode": None, "launched": True}
    tail = "\n".join(stderr.strip().splitlines()[-ERROR_LINES:])
    if proc.returncode == 0 and done(run_dir, expected):
        status = {"status": "ok"}
    elif _STOPPING.is_set():
        status = {"status": "stopped", "error": f"stopped (exit code {proc.returncode}): {tail}"}
    else:
        if proc.returncode == 0:  # the recipe ended well, yet its files do not say done
            why = "the run's files do not say it finished " + _unfinished(run_dir, expected)
            tail = f"{why}\n{tail}".strip()
        status = {"status": "failed", "error": f"exit code {proc.returncode}: {tail}"}
    return {**status, "returncode": proc.returncode, "launched": True, **note}


def _unfinished(run_dir: Path, expected: dict | None) -> str:
    if not finished_run(run_dir):
        return "(no valid eval.json at the budget beside last.pt)"
    changed = config_differences(recorded_config(run_dir), expected or {}, SWEEP_MAY_CHANGE)
    return f"with these settings (config.json differs in {', '.join(changed[:5])})"


def run_sweep(
    specs: Iterable[RunSpec],
    root: Path,
    command: Callable[[RunSpec, Path], list[str]],
    *,
    jobs: int | None = None,
    backend: str = "local",
    cpus_per_run: int = 1,
    cwd: Path | None = None,
    progress: bool = True,
    expected: dict[str, dict] | None = None,
) -> dict[str, dict]:
    """Run every spec not yet done under ``root/{spec.name}``; returns {name: status}.

    `command(spec, run_dir)` is the argv of one run. ``backend="local"`` runs `jobs` at a time
    (default: every core, ``os.cpu_count() // cpus_per_run``); ``backend="ray"`` submits each run
    as a Ray task asking for `cpus_per_run` CPUs, on the Ray instance already initialised or the
    one ``ray.init()`` finds (``RAY_ADDRESS``). A failed run is recorded and the others go on.
    `expected` maps a run's name to its resolved config: a run counts as done only where its
    files say so with those settings (`done`), whatever its ``status.json`` says.
    """
    if backend not in ("local", "ray"):
        raise ValueError(f"backend={backend!r} is not known; accepted: local, ray")
    root, cwd = Path(root), Path(cwd or os.getcwd())
    specs = list(specs)
    expected = expected or {}
    statuses = {s.name: read_status(root / s.name) for s in specs}
    results = {
        k: v
        for k, v in statuses.items()
        if v and v.get("status") == "ok" and done(root / k, expected.get(k))
    }
    todo = [s for s in specs if s.name not in results]
    calls = [
        (asdict(s), command(s, root / s.name), str(root / s.name), str(cwd), expected.get(s.name))
        for s in todo
    ]
    bar = tqdm.tqdm(
        total=len(specs), initial=len(results), unit="run", disable=not progress, file=sys.stdout
    )
    bar.set_description(f"sweep ({len(results)} already done)")
    try:
        runner = _run_ray if backend == "ray" else _run_local
        for name, status in runner(calls, jobs, cpus_per_run):
            results[name] = status
            bar.update(1)
            if status["status"] != "ok":
                bar.write(f"{status['status']}: {name}: {status['error'].splitlines()[-1]}")
            elif status.get("recovered"):
                bar.write(f"ok: {name}: {status['recovered']}")
    finally:
        bar.close()
    return results


def _name(call) -> str:
    return Path(call[2]).name


def _run_local(calls, jobs, cpus_per_run):
    """Run the calls `jobs` at a time. On Ctrl-C the runs in progress (which get the same
    SIGINT) checkpoint and stop, and the queued ones never start; SIGTERM to this process does
    the same, passing the SIGTERM on to the runs in progress (a background sweep ignores
    SIGINT). Either way each stopped run records its attempt."""
    jobs = jobs or max(1, (os.cpu_count() or 1) // cpus_per_run)
    pool = ThreadPoolExecutor(max_workers=jobs)
    _STOPPING.clear()
    main = threading.current_thread() is threading.main_thread()  # where signals are handled
    previous = signal.signal(signal.SIGTERM, _stop) if main else None
    if main and signal.getsignal(signal.SIGINT) is signal.SIG_IGN:  # `cmd &` in a script, nohup
        print(
            "SIGINT is ignored here (a background job: the shell set it so, as POSIX shells "
            f"do); stop this sweep with kill {os.getpid()} (SIGTERM)",
            file=sys.stderr,
        )
    try:
        futures = {pool.submit(run_one, *call): _name(call) for call in calls}
        for future in as_completed(futures):
            yield futures[future], future.result()
    except BaseException:  # Ctrl-C, or the caller closing the generator on its own Ctrl-C
        if not _STOPPING.is_set() and not _in_foreground():  # a `kill -INT` to this process
            _signal_runs(signal.SIGINT)  # alone: the runs did not get it
        _STOPPING.set()
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    finally:
        pool.shutdown(wait=True)
        if main:
            signal.signal(signal.SIGTERM, previous or signal.SIG_DFL)


def _stop(signum, frame):
    """SIGTERM: pass it on to every run in progress, then stop as on Ctrl-C."""
    _STOPPING.set()
    _signal_runs(signal.SIGTERM)
    raise KeyboardInterrupt(f"stopped by {signal.Signals(signum).name}")


def _signal_runs(sig) -> None:
    with _CHILDREN_LOCK:
        for proc in _CHILDREN:
            proc.send_signal(sig)


def _in_foreground() -> bool:
    """Whether this process is in its terminal's foreground process group, where a Ctrl-C
    reaches its runs as well (they share the group)."""
    try:
        return os.tcgetpgrp(sys.stdin.fileno()) == os.getpgrp()
    except (OSError, ValueError, AttributeError):  # no terminal, or stdin closed
        return False


def _run_ray(calls, jobs, cpus_per_run):
    import ray

    if not ray.is_initialized():
        ray.init()  # RAY_ADDRESS, or the --ray-address the caller exported, or a local instance
    task = ray.remote(num_cpus=cpus_per_run, max_retries=0)(run_one)
    pending = {task.remote(*call): call for call in calls}
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        call = pending.pop(ready[0])
        try:
            status = ray.get(ready[0])
        except Exception as err:  # the task itself died (a lost node, a killed worker)
            status = {"status": "failed", "error": f"ray task failed: {err!r}", "spec": call[0]}
            with contextlib.suppress(OSError):  # the driver may not see the run's directory
                write_json_atomic(status, Path(call[2]) / STATUS)
        yield _name(call), status


def summarize_sweep(results: dict[str, dict]) -> str:
    """One line of counts, then a line for every run that is not ok (failed, or busy: held by
    another process)."""
    other = {k: v for k, v in results.items() if v["status"] != "ok"}
    lines = [f"{len(results) - len(other)}/{len(results)} runs ok"]
    lines += [
        f"  {v['status']} {k}: {v['error'].splitlines()[-1]}" for k, v in sorted(other.items())
    ]
    return "\n".join(lines)


HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n"


def ray_host_port(address: str | None) -> tuple[str, str]:
    """The host and port of a Ray address (``("", "")`` for ``auto`` or none); a `ValueError`
    where it is neither auto nor host:port."""
    if address in (None, "auto"):
        return "", ""
    host, _, port = address.removeprefix("ray://").rpartition(":")
    if host.startswith("[") and host.endswith("]"):  # an IPv6 address, [::1]:6379
        host = host[1:-1]
    if not (host and "/" not in host and port.isdigit() and 0 < int(port) < 65536):
        raise ValueError(
            f"--ray-address (or RAY_ADDRESS) {address!r} is not accepted; accepted: auto, "
            "host:port or ray://host:port (an IPv6 host in brackets, a port in [1, 65535])"
        )
    return host, port


def speaks_grpc(connection, seconds: float = 5.0) -> bool:
    """Whether the peer of `connection` answers an HTTP/2 client preface as a gRPC server (a
    Ray GCS) must: with a SETTINGS frame first (RFC 9113, 3.4). An HTTP/1 server, a dashboard
    or a silent port does not, and Ray would retry it for minutes."""
    connection.settimeout(seconds)
    try:
        connection.sendall(HTTP2_PREFACE + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0]))  # our SETTINGS
        header = b""
        while len(header) < 9:
            chunk = connection.recv(9 - len(header))
            if not chunk:
                return False
            header += chunk
    except OSError:
        return False
    return header[3] == 0x04  # the frame type of SETTINGS
