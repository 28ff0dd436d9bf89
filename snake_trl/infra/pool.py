"""A process pool that a Ctrl-C leaves at once."""

from __future__ import annotations

import contextlib


@contextlib.contextmanager
def process_pool(jobs: int):
    """A `ProcessPoolExecutor` of `jobs` workers that a Ctrl-C (or any error) leaves at once:
    the workers are terminated and queued tasks cancelled, instead of the executor's exit
    waiting for the tasks in flight, which may take minutes. On an error every
    multiprocessing child of this process is terminated: the recipes that use it start no
    others."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    pool = ProcessPoolExecutor(jobs)
    try:
        yield pool
    except BaseException:
        for child in multiprocessing.active_children():
            child.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
