"""``snake-trl``: every recipe as one installed command.

    snake-trl train ppo collector.total_frames=2000
    snake-trl evaluate artifacts/runs/<run>/last.pt --out artifacts/runs/<run>
    snake-trl plot artifacts/runs/<run> --out reward.png
    snake-trl sweep --out artifacts/studies/seeds --seeds 0-2

A subcommand runs the recipe of its name with the arguments after it: ``recipes/<name>.py`` in a
checkout, installed as ``snake_trl.recipes.<name>`` by a wheel. So ``snake-trl train ppo ...``
and ``python recipes/ppo_snake.py ...`` are the same code, with the same arguments and the same
``--help``. The list below is read from the recipes' docstrings without importing them.
"""

from __future__ import annotations

import ast
import contextlib
import importlib
import importlib.util
import os
import sys

from snake_trl.quiet import STOP_SIGNALS, _exit_at_start, quiet_start

COMMANDS = {
    "train ppo": "ppo_snake",
    "train trpo": "trpo_snake",
    "train es": "es_snake",
    "evaluate": "evaluate",
    "plot": "plot_curves",
    "sweep": "sweep",
    "baselines": "baselines",
    "frontier": "frontier",
    "matched-speed": "matched_speed",
    "report": "report",
    "replay-check": "replay_check",
}
"""Subcommand -> recipe module."""
PACKAGE = "snake_trl.recipes"
HELP = ("-h", "--help")


def summary(module: str) -> str:
    """The first line of a recipe's docstring, read from its source."""
    spec = importlib.util.find_spec(f"{PACKAGE}.{module}")
    if spec is None or spec.origin is None:
        return "(not installed)"
    with open(spec.origin, encoding="utf-8") as f:
        doc = ast.get_docstring(ast.parse(f.read())) or ""
    return doc.splitlines()[0] if doc else ""


def usage(prefix: str = "") -> str:
    """The subcommands (those under `prefix`, e.g. ``"train"``) with what each does."""
    names = [c for c in COMMANDS if c.startswith(prefix)]
    width = max(len(c) for c in names)
    lines = [
        f"usage: snake-trl {prefix + ' ' if prefix else ''}<command> [arguments]",
        "",
        "commands (each takes --help):",
        *(f"  {c:<{width}}  {summary(COMMANDS[c])}" for c in names),
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """The ``snake-trl`` command; `argv` None reads ``sys.argv``, as the installed command does,
    which then exits quietly on a signal while its recipe loads (`quiet_start`)."""
    if argv is None:
        quiet_start("__main__")
    try:
        return _main(sys.argv[1:] if argv is None else list(argv))
    except BrokenPipeError:  # `snake-trl --help | head`: the reader left; so do we, quietly
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 (Python's advice for a closed pipe)
        return 1


def _main(argv: list[str]) -> int:
    if not argv or argv[0] in HELP:
        print(usage())
        return 0 if argv else 2
    if argv[0] == "--version":
        from snake_trl import __version__

        print(f"snake-trl {__version__}")
        return 0
    command, rest = argv[0], argv[1:]
    if command not in COMMANDS:
        groups = {c.split()[0] for c in COMMANDS if " " in c}
        if command in groups:
            if not rest or rest[0] in HELP:
                print(usage(command))
                return 0 if rest else 2
            command, rest = f"{command} {rest[0]}", rest[1:]
        if command not in COMMANDS:
            accepted = ", ".join(COMMANDS)
            print(f"error: command {command!r} is not known; accepted: {accepted}", file=sys.stderr)
            return 2
    try:  # importing torch and TorchRL takes seconds: a Ctrl-C then is no traceback either
        module = importlib.import_module(f"{PACKAGE}.{COMMANDS[command]}")
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    sys.argv[0] = f"snake-trl {command}"  # argparse's prog and usage lines
    return run_recipe(module.main, rest)


def run_recipe(main, argv: list[str]) -> int:
    """Run a recipe's ``main(argv)`` and return its exit code (0 if it returns None): a
    `ConfigError` (any bad value the library checks: a config, an env argument), or a
    `ValueError` that names the accepted values (the library's own checks say "accepted"),
    exits with 2, a `RunFinished` (nothing to do) with 0, and a `TrainingError` or a file that
    cannot be read or written (a full disk, a path that is a file) with 1, each with a
    one-line message. Ctrl-C (or SIGINT) that the
    recipe did not handle itself stops its worker processes and exits with 130 at once, with
    no traceback; so does SIGTERM.

    Every command computes on one thread a process (``OMP_NUM_THREADS``, unless set): its work
    is parallel over processes (collector workers, scoring pools), and a small network's layer
    on threads that wait for a busy core takes milliseconds."""
    from snake_trl.errors import ConfigError, RunFinished, TrainingError

    replaced = _signals_interrupt()
    threads = os.environ.setdefault("OMP_NUM_THREADS", "1")  # torch reads it as it loads
    if "torch" in sys.modules and threads.isdigit() and int(threads) > 0:
        sys.modules["torch"].set_num_threads(int(threads))
    interrupted = False
    try:
        return main(argv) or 0
    except KeyboardInterrupt:
        interrupted = True
        _exit_interrupted()
    except SystemExit as err:
        if err.code == 130:  # the recipe stopped on a signal: a second one is ignored too
            interrupted = True
            _ignore_signals()
        raise
    except RunFinished as done:
        print(done)
        return 0
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    except ValueError as err:
        if "accepted" not in str(err):
            raise
        print(f"error: {str(err).splitlines()[0]}", file=sys.stderr)
        raise SystemExit(2) from None
    except TrainingError as err:
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(1) from None
    except RuntimeError as err:  # pathlib's resolve() of a link that leads back to itself
        if not str(err).startswith("Symlink loop"):
            raise
        print(f"error: {err}; accepted: a path whose links end", file=sys.stderr)
        raise SystemExit(2) from None
    except BrokenPipeError:  # the reader of our output left (`| head`): one line, no traceback
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 (Python's advice for a closed pipe)
        with contextlib.suppress(OSError):
            print("error: the command's output was closed (its reader left)", file=sys.stderr)
        raise SystemExit(1) from None
    except OSError as err:
        where = f": {err.filename}" if err.filename else ""
        print(f"error: {err.strerror or err}{where}", file=sys.stderr)
        raise SystemExit(1) from None
    finally:
        if not interrupted:  # the caller's handlers again (a test, an interactive session)
            import signal

            for sig, handler in replaced.items():
                signal.signal(sig, handler)


def _ignore_signals():
    """A second signal (`timeout` sends one to the group too; a second Ctrl-C) while a stopped
    command exits would break its exit with a traceback, or kill it once Python's finalization
    has dropped its handlers; off the main thread signals are the main thread's (ValueError).
    A script ends here; an interactive session (no __main__ file) keeps its Ctrl-C."""
    import contextlib
    import signal

    if hasattr(sys.modules["__main__"], "__file__"):
        for sig in STOP_SIGNALS:
            with contextlib.suppress(ValueError):
                signal.signal(sig, signal.SIG_IGN)


def _exit_interrupted():
    import multiprocessing

    _ignore_signals()
    for child in multiprocessing.active_children():  # workers that would otherwise finish
        child.terminate()  # their tasks while the interpreter's exit waits on them
    print("interrupted", file=sys.stderr)
    # a terminated worker's pipe can fail a pool thread as the interpreter shuts down: said
    # once as "Exception ignored ...", it is noise after "interrupted"
    sys.unraisablehook = lambda unraisable: None
    raise SystemExit(130) from None  # exit hooks run: a run's lock is released


def _interrupt(signum, frame):
    """A stop signal as KeyboardInterrupt, except inside a destructor, where Python would
    print the exception and drop it (the run would go on): there it comes 10 ms later."""
    import signal

    from snake_trl.train.signals import in_destructor

    if in_destructor(frame):
        signal.setitimer(signal.ITIMER_REAL, 0.01)  # SIGALRM: `_interrupt` again
        return
    raise KeyboardInterrupt


def _signals_interrupt() -> dict:
    """SIGINT, SIGTERM and SIGHUP stop a command as Ctrl-C does (`_interrupt`; its pool workers
    terminated, exit 130), where nothing else handles them: by default Python dies at SIGTERM
    at once and leaves its workers running. A training recipe installs its own handler (it
    checkpoints first). Returns the handlers replaced."""
    import signal

    replaced, ours = {}, (signal.SIG_DFL, signal.default_int_handler, _exit_at_start)
    for sig in (*STOP_SIGNALS, signal.SIGALRM):
        try:
            if signal.getsignal(sig) in ours:
                replaced[sig] = signal.signal(sig, _interrupt)
        except ValueError:  # not the main thread: signals are the main thread's
            pass
    return replaced


def parse_args(parser, argv: list[str] | None = None):
    """``parser.parse_args(argv)``, where a ``config=<file>`` argument (YAML or JSON) gives the
    command's flags as a mapping: ``out: artifacts/x`` is ``--out artifacts/x``, a list is
    several values, ``true`` a bare switch (``false`` leaves it off), and a positional is named
    by its own name (``sweeps: [a, b]``); ``null`` leaves a flag at its default. Flags on the
    command line after it win, and its positionals follow the file's; an unknown key, or a list
    for a flag of one value, is an error
    that names it. The file's text is literal, as the command line's (``${x}`` is no
    interpolation). This is every command's rule: ``config=`` holds the command's own flags
    (a sweep's runs get theirs in its ``overrides``)."""
    from snake_trl.errors import ConfigError
    from snake_trl.train.parsing import read_config_file

    argv = sys.argv[1:] if argv is None else list(argv)
    files = [a for a in argv if a.startswith("config=")]
    parser.error = getattr(parser, "_own_error", parser.error)  # one file's attribution at most
    _refuse_repeated(parser, argv)
    if not files:
        return parser.parse_args(argv)
    if len(files) > 1:
        parser.error(f"config= is given {len(files)} times; accepted: once")
    from omegaconf import OmegaConf

    try:
        path = files[0].split("=", 1)[1]
        given = OmegaConf.to_container(
            read_config_file(path, "its flags, as out: artifacts/x"), resolve=True
        )
    except ConfigError as err:
        parser.error(str(err))
    actions = {a.dest: a for a in parser._actions if a.dest != "help"}
    flags, positionals, named = [], [], []
    for key, value in given.items():
        action = actions.get(str(key).replace("-", "_"))
        if action is None:
            accepted = ", ".join(sorted(actions))
            parser.error(f"{files[0]}: {key!r} is not a setting; accepted: {accepted}")
        values = [str(v) for v in value] if isinstance(value, list) else [str(value)]
        if value is None:  # null: the flag's default
            continue
        if isinstance(value, list) and action.nargs in (None, "?"):
            parser.error(f"{files[0]}: {key}={value!r} is a list; accepted: one value")
        items = value if isinstance(value, list) else [value]
        if any(isinstance(v, (dict, list)) for v in items):  # its text would be taken for a value
            parser.error(f"{files[0]}: {key}={value!r} is not a value; accepted: a value or a list")
        if not action.option_strings:
            positionals += values
        elif action.nargs == 0:  # a switch
            if not isinstance(value, bool):
                parser.error(f"{files[0]}: {key}={value!r}; accepted: true or false")
            flags += [action.option_strings[-1]] if value else []
        else:
            flags += [action.option_strings[-1], *values]
        named += action.option_strings
    rest = [a for a in argv if a not in files]
    _attribute_errors(parser, named, rest, files[0])
    # the command line's positionals follow the file's, whatever flags stand between them
    return parser.parse_intermixed_args([*positionals, *flags, *rest])


def _refuse_repeated(parser, argv: list[str]) -> None:
    """An argparse error for a flag of one value given twice on the command line (``--seed 1
    --seed 2``): argparse keeps the last and drops the first unsaid. A flag that collects
    (``append``, ``count``) may repeat; a ``config=`` file's flags give way to the command's."""
    import argparse

    given = {}
    for token in argv:
        if token == "--":
            break
        flag = token.split("=", 1)[0]
        action = parser._option_string_actions.get(flag)
        if action is None and flag.startswith("--"):  # an abbreviation, as argparse takes it
            found = {a for s, a in parser._option_string_actions.items() if s.startswith(flag)}
            action = found.pop() if len(found) == 1 else None
        collects = (argparse._AppendAction, argparse._CountAction, argparse._ExtendAction)
        if action is not None and not isinstance(action, collects):
            given.setdefault(action.option_strings[-1], []).append(token)
    for flag, tokens in given.items():
        if len(tokens) > 1:
            shown = f" ({' '.join(tokens)})" if any(t != flag for t in tokens) else ""
            parser.error(f"{flag} is given {len(tokens)} times{shown}; accepted: once")


def _attribute_errors(parser, flags: list[str], argv: list[str], source: str) -> None:
    """From now on, an error of `parser` (argparse's own, or the recipe's checks after it)
    that names one of `flags`, set by the file `source` and not on the command line `argv`,
    says ``(from <source>)``: the user never typed that flag."""
    import re

    typed = {a.split("=", 1)[0] for a in argv if a.startswith("-")}
    flags = [f for f in flags if f not in typed]
    error = parser._own_error = parser.error

    def attributed(message: str):
        if any(re.search(rf"(?<![\w-]){re.escape(f)}(?![\w-])", message) for f in flags):
            message += f" (from {source})"
        error(message)

    parser.error = attributed


def only_with(parser, args, needs: str, dests: tuple[str, ...]) -> None:
    """An argparse error for the first of the flags `dests` set away from its default, in a
    command that lacks `needs` (what uses them, ``--optimize``): a flag that would be ignored
    is refused, not dropped."""
    for dest in dests:
        value = getattr(args, dest)
        if value != parser.get_default(dest):
            flag = f"--{dest.replace('_', '-')}"
            parser.error(f"{flag}={str(value)!r} is for {needs}; accepted: {needs}, or no {flag}")


def dir_arg(text: str):
    """An argparse type for an output directory: `path_arg`'s, refusing an existing file."""
    import argparse

    path = path_arg(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a file; accepted: a directory")
    return path


def file_arg(text: str):
    """An argparse type for an output file: `path_arg`'s, refusing an existing directory."""
    import argparse

    path = path_arg(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a directory; accepted: a file")
    return path


def ints_arg(low: int, high: int):
    """An argparse type: a list of integers (``0-4``, ``0,3``) within [low, high], with
    `snake_trl.infra.grid.parse_ints`' message for bad input."""
    import argparse

    from snake_trl.infra.grid import parse_ints

    def parse(text: str) -> list[int]:
        try:
            return parse_ints(text, low, high)
        except ValueError as err:
            raise argparse.ArgumentTypeError(str(err)) from None

    return parse


def path_arg(text: str):
    """An argparse type: a `Path`, refusing the empty text (which `Path` reads as ``.``) and a
    path under a file (no folder can be made there)."""
    import argparse
    from pathlib import Path

    if not text.strip():  # "" is read as ".", and " " is a folder named by a space
        raise argparse.ArgumentTypeError(f"{text!r} is not accepted; accepted: a path")
    from snake_trl.infra.files import file_in_the_way

    path = Path(text)
    under = file_in_the_way(path)
    if under is not None:
        raise argparse.ArgumentTypeError(
            f"{text!r} lies under the file {str(under)!r}; accepted: a path whose folders are "
            "folders (Not a directory)"
        )
    return path
