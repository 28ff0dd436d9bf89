"""The errors the package raises on purpose, each caught by the command line and shown as one
line (`snake_trl.cli.run_recipe`). Every layer may import this module; it imports nothing."""


class ConfigError(ValueError):
    """A bad config value; the message names the key, the value and what is accepted."""


class UnknownField(ConfigError, TypeError):
    """A keyword that is no field of a config: a `ConfigError` naming it and the fields, and a
    `TypeError` as Python's own for an unexpected keyword is, so that a wrapper that retries
    without an optional keyword (TorchRL's `GymEnv` with ``frameskip``) still can."""


class TrainingError(RuntimeError):
    """Training cannot go on (a diverged update, an env that only faults); the message says
    why, and the last good ``last.pt`` is kept."""


class RunFinished(Exception):
    """Nothing to do: a resume of a run that already finished at the budget asked for. The
    command says so and exits 0, leaving the run as it is."""


class LockHeld(RuntimeError):
    """The run directory is locked by a live owner; the message names it."""
