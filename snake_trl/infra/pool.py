"""A process pool that a Ctrl-C leaves at once, and child processes that leave Ctrl-C to it."""

from __future__ import annotations

import contextlib
import signal


def _worker_signals() -> None:
    """A worker leaves its stop to the command: it ignores the terminal's Ctrl-C (sent to the
    whole process group) and its hang-up (SIGHUP, the same), and dies at once on the SIGTERM
    of the command's `terminate`, not by the command's own SIGTERM handler, which it would
    inherit and report as a traceback."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


@contextlib.contextmanager
def ctrl_c_deferred():
    """Processes started inside it (TorchRL's collector workers) begin with SIGINT blocked, as a
    blocked mask passes through fork and exec: a terminal's Ctrl-C, sent to the whole group,
    no longer lands in their imports as a traceback; their parent stops them. This process
    gets a Ctrl-C that came meanwhile when it leaves the block."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


@contextlib.contextmanager
def process_pool(jobs: int):
    """A `ProcessPoolExecutor` of `jobs` workers that a Ctrl-C (or any error) leaves at once:
    the workers are terminated and queued tasks cancelled, instead of the executor's exit
    waiting for the tasks in flight, which may take minutes. On an error every
    multiprocessing child of this process is terminated: the recipes that use it start no
    others."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    pool = ProcessPoolExecutor(jobs, initializer=_worker_signals)
    try:
        yield pool
    except BaseException:
        for child in multiprocessing.active_children():
            child.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
