"""A process pool that a Ctrl-C leaves at once."""

from __future__ import annotations

import contextlib
import signal


def _worker_signals() -> None:
    """A worker leaves its stop to the command: it ignores the terminal's Ctrl-C (sent to the
    whole process group) and dies at once on the SIGTERM of the command's `terminate`, not by
    the command's own SIGTERM handler, which it would inherit and report as a traceback."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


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
