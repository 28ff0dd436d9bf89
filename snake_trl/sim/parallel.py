"""A `ParallelEnv` that leaves the cores to its workers while it waits for them."""

from __future__ import annotations

import time

from torchrl.envs import ParallelEnv


class YieldingParallelEnv(ParallelEnv):
    """`torchrl.envs.ParallelEnv` whose parent sleeps between polls of its workers.

    TorchRL's parent process spin-polls shared-memory flags until every worker has stepped.
    That is free when there is a spare core, but on a 2-core machine running 2 physics workers
    the spin takes the core a worker needs, and 2 workers collect more slowly than 1. Here the
    parent sleeps `poll_s` between polls (a 3-4 ms physics step loses at most that much), then
    hands over to TorchRL's own wait, which clears the flags and reports a dead worker or a
    timeout (``BATCHED_PIPE_TIMEOUT``).
    """

    poll_s = 2e-4
    _liveness_every = 1000

    def _wait_for_workers(self, workers_range):
        if self._use_buffers:
            flags, index = self._shm_done_flags, self._worker_indices
            deadline = time.monotonic() + self.BATCHED_PIPE_TIMEOUT
            polls = 0
            while not all(flags[index[i]] for i in workers_range):
                time.sleep(self.poll_s)
                polls += 1
                if polls % self._liveness_every == 0 and (
                    not all(self._workers[i].is_alive() for i in workers_range)
                    or time.monotonic() > deadline
                ):
                    break  # TorchRL's own wait reports the dead worker or the timeout
        super()._wait_for_workers(workers_range)

    def _step(self, tensordict):
        # torchrl's dead-worker check terminates the live workers, waits 0.1 s and closes them;
        # a worker slower to exit makes close() raise ValueError, hiding which worker died
        try:
            return super()._step(tensordict)
        except ValueError as err:
            if "Cannot close a process" not in str(err):
                raise
            dead = [
                f"worker {i} (exit code {p.exitcode})"
                for i, p in enumerate(self._workers)
                if not p._closed and not p.is_alive()
            ]
            raise RuntimeError(f"At least one process failed: {', '.join(dead)}") from err
