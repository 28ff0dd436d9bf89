"""Stopping a training run by SIGINT, SIGTERM or SIGHUP: between batches, between an update's
minibatches, at once while a batch is collected, or at the final evaluation's next step."""

from __future__ import annotations

import signal
from pathlib import Path

from snake_trl.quiet import STOP_SIGNALS


def in_destructor(frame) -> bool:
    """Whether a signal handler's `frame` runs inside a ``__del__``: an exception raised there
    is printed and dropped by Python (PyBullet's ``BulletClient.__del__`` disconnects), so a
    stop raised there would be lost."""
    while frame is not None:
        if frame.f_code.co_name == "__del__":
            return True
        frame = frame.f_back
    return False


class Stopped(Exception):
    """A signal arrived during the final evaluation, or during an update (`Trainer.check_stop`);
    the message is the signal's name."""


class StopRequest:
    """SIGINT, SIGTERM and SIGHUP ask the loop to stop at the end of the current batch, so the
    checkpoint it writes never holds a half-applied update; while a batch is being collected
    (`collecting`) they stop it at once, the batch dropped, as a long batch would hold the run
    for minutes."""

    def __init__(self):
        self.requested, self.collecting = None, False
        self._previous = {
            sig: signal.signal(sig, self._request)
            for sig in STOP_SIGNALS
            if sig != signal.SIGHUP or signal.getsignal(sig) is not signal.SIG_IGN  # nohup's
        }

    def _request(self, signum, frame):
        self.requested = signal.Signals(signum).name
        if self.collecting and not in_destructor(frame):  # else: at the batch's end
            raise Stopped(self.requested)

    def restore(self):
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def signal_stops_collection(batches, stop: StopRequest, last: Path):
    """`batches`, where a signal while one is collected stops the run at once (exit 130)."""
    iterator = iter(batches)
    while True:
        stop.collecting = True
        try:
            data = next(iterator)
        except StopIteration:
            return
        except Stopped as err:
            then = f"resume with resume={last}" if last.is_file() else "start the run again"
            print(f"stopped by signal {err} while a batch was collected (it is dropped); {then}")
            raise SystemExit(130) from None
        finally:
            stop.collecting = False
        yield data
