"""A quiet start: a SIGINT, SIGTERM or SIGHUP while a command loads (numpy, gymnasium, torch
and TorchRL: seconds, before anything is written) prints ``interrupted`` and exits with 130 at
once, not a traceback. Imports nothing of the package, so that ``snake_trl/__init__.py`` can
start with it.
"""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

_HERE = Path(__file__).resolve().parent
RECIPE_FOLDERS = (_HERE.parent / "recipes", _HERE / "recipes")
"""Where the recipes live: the checkout's ``recipes/`` and the installed ``snake_trl.recipes``."""
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
"""The signals that stop a command as Ctrl-C does (SIGHUP: its terminal closed), each where the
caller has not set it aside (``nohup`` ignores SIGHUP; it stays ignored)."""


def quiet_start(name: str) -> None:
    """Called by a recipe before its imports, with its ``__name__``: run as a script, a signal
    while it loads exits quietly (see the module docstring); `snake_trl.cli.run_recipe` takes
    over when the recipe's ``main`` starts. A signal the caller ignores (``nohup``, a shell's
    ``&``) stays ignored; an imported recipe changes nothing."""
    if name != "__main__":
        return
    for sig in STOP_SIGNALS:
        if signal.getsignal(sig) in (signal.SIG_DFL, signal.default_int_handler):
            signal.signal(sig, _exit_at_start)


def quiet_start_of_a_command() -> None:
    """`quiet_start` from the package's first import where the process is the ``snake-trl``
    command or a recipe run as a script: their own call comes after ``import snake_trl``, which
    loads numpy and gymnasium first. A user's script is left as it is."""
    main = getattr(sys.modules.get("__main__"), "__file__", None)
    if main is None:
        return
    path = Path(main).resolve()
    if path.name == "snake-trl" or (path.suffix == ".py" and path.parent in RECIPE_FOLDERS):
        quiet_start("__main__")


def _exit_at_start(signum, frame):
    sys.stdout.flush()
    print("interrupted", file=sys.stderr, flush=True)
    os._exit(130)
