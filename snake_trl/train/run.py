"""Run directories of the training recipes: the config, the logger, the checkpoints, the lock,
and the config of a resumed run."""

from __future__ import annotations

import atexit
import dataclasses
import importlib.util
import os
import shutil
import time
from pathlib import Path

from torchrl.record.loggers import CSVLogger, get_logger

from snake_trl.errors import ConfigError, LockHeld, TrainingError
from snake_trl.infra.files import write_json_atomic, write_text_atomic
from snake_trl.infra.lock import RunLock
from snake_trl.infra.rundir import (
    UNSET,
    config_differences,
    config_leaves,
    read_eval,
    run_above,
    run_below,
    run_files,
)
from snake_trl.train.checkpoints import FORMAT, load_checkpoint, save_atomic
from snake_trl.train.parsing import parse_config, to_dict

NEVER_SAVED = {"config.json", "logs"}
"""What a run directory holds before its first checkpoint."""


class Run:
    """A run directory: resolved config, logger, checkpoints and the final evaluation.

    ``{run_root}/{recipe}__{preset}__{seed}__{time}/`` (or ``logger.run_dir``) holds
    ``config.json``, ``logs/`` (the torchrl logger's files), ``last.pt``, ``best.pt`` and
    ``eval.json``. The run holds the directory's `RunLock` while it lives. A new run refuses a
    directory that already holds a run; ``resume=<dir>/last.pt`` continues that run in place,
    and a resume from any other checkpoint (``best.pt``, or with another ``logger.run_dir``)
    branches into a new directory, leaving the original run as it was.
    """

    def __init__(self, recipe: str, cfg, frames: int = 0, logger_state: dict | None = None):
        self.recipe, self.cfg = recipe, cfg
        self.dir, self.in_place = self._directory(recipe, cfg)
        outer = run_above(self.dir)
        if outer is not None:  # its logs and checkpoints would be the outer run's files
            raise ConfigError(
                f"logger.run_dir={str(self.dir)!r} lies inside the run directory {str(outer)!r}; "
                "accepted: a directory outside any run's"
            )
        inner = None if self.in_place else run_below(self.dir)
        if inner is not None:  # a sweep's folder, a run root: the runs below would share files
            raise ConfigError(
                f"logger.run_dir={str(self.dir)!r} holds the run directory {str(inner)!r}; "
                "accepted: a directory that holds no run"
            )
        self.lock = RunLock(self.dir)
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
            self.lock.acquire()
        except LockHeld as err:
            raise ConfigError(f"logger.run_dir: {err}") from None
        except OSError as err:
            given = "run_dir" if cfg.logger.run_dir or self.in_place else "run_root"
            value = self.dir if given == "run_dir" else cfg.logger.run_root
            raise _unusable(f"logger.{given}", value, err) from None
        atexit.register(self.lock.release)
        try:
            self._open(cfg, frames, logger_state)
        except BaseException:
            self.lock.release()
            raise

    def _open(self, cfg, frames: int, logger_state: dict | None):
        held = run_files(self.dir)
        if held and not self.in_place and set(held) <= NEVER_SAVED:
            # stopped before its first checkpoint ("nothing is saved: start the run again"): a
            # run that holds nothing to resume from is started anew, its logs cleared
            print(f"{self.dir} holds a run that saved no checkpoint: it starts anew")
            shutil.rmtree(self.dir / "logs", ignore_errors=True)
            held = []
        if held and not self.in_place:
            raise ConfigError(
                f"logger.run_dir={str(self.dir)!r} already holds a run ({', '.join(held)}); "
                "choose a new directory, or continue that run with "
                f"resume={self.dir / 'last.pt'}"
            )
        if cfg.resume and not self.in_place:
            print(f"resume={cfg.resume} branches into a new run directory: {self.dir}")
        if self.in_place:
            self._drop_rows_after(frames)
        # A finished run trained on past its budget stays finished, files and all, until the
        # extension's first checkpoint exists: then its evaluation is kept as eval_<frames>.json
        # and config.json records the new budget (`save`).
        finished = read_eval(self.dir) if self.in_place else None
        extends = finished and finished["frames"] < cfg.collector.total_frames
        self._extends = finished if extends else None
        if self._extends is None:
            self._write_config()
        # a resume in place logs on to the same logger run (W&B's run id); a branch starts anew
        state = logger_state if self.in_place else None
        self.logger = make_logger(to_dict(cfg), self.dir, state)

    def _write_config(self):
        try:
            write_json_atomic(to_dict(self.cfg), self.dir / "config.json")
        except OSError as err:
            raise _unusable("logger.run_dir", self.dir, err) from None

    @staticmethod
    def _directory(recipe: str, cfg) -> tuple[Path, bool]:
        """The run's directory, and whether the run continues the one already in it."""
        resume = Path(cfg.resume).resolve() if cfg.resume else None
        if cfg.logger.run_dir:
            directory = Path(cfg.logger.run_dir)
        elif resume is not None and resume.name == "last.pt":
            directory = resume.parent
        else:
            preset = Path(cfg.env.preset).stem
            stamp = time.strftime("%Y%m%d-%H%M%S")
            base = Path(cfg.logger.run_root) / f"{recipe}__{preset}__{cfg.seed}__{stamp}"
            directory, n = base, 1
            while directory.exists():  # another run of the same name started this second
                n += 1
                directory = base.with_name(f"{base.name}-{n}")
        in_place = resume is not None and resume == (directory / "last.pt").resolve()
        return directory, in_place

    def _drop_rows_after(self, frames: int):
        """A run killed after logging a batch but before its checkpoint would log that batch
        twice on resume: drop the CSV rows past the checkpoint's frames (and a row cut off
        mid-write). Other logger backends keep what they wrote."""
        for path in sorted((self.dir / "logs").glob("**/*.csv")):
            lines = path.read_text().splitlines()
            kept = [line for line in lines if _step(line) is not None and _step(line) <= frames]
            if kept != lines:
                write_text_atomic("".join(f"{line}\n" for line in kept), path)

    def log(self, metrics: dict, step: int):
        """Log scalars; NaN (a time to target never reached) is logged as NaN, not dropped.
        Not into a directory the run no longer holds (the logger would make it again)."""
        self._check_held()
        for name, value in metrics.items():
            self.logger.log_scalar(name, float(value), step=step)

    def _check_held(self):
        """A `TrainingError` if the run's directory lost its lock or config (moved, deleted or
        emptied under the run, or taken by another process): nothing more is written there."""
        held = [self.dir / "config.json"] * (self._extends is None)
        lost = [f.name for f in held if not f.is_file()]
        if not self.lock.held():  # deleted, or taken by another process since
            holder = self.lock.holder()
            lost.insert(
                0,
                self.lock.path.name
                if holder is None
                else f"{self.lock.path.name} (now held by {self.lock.describe(holder)})",
            )
        if lost:  # the directory was deleted or emptied under the run
            raise TrainingError(
                f"the run directory {self.dir} lost its {' and '.join(lost)} while the run "
                "trained (moved or deleted by hand?); the run stops without writing into it, since "
                "another process may hold it now: start a new run, or resume from a checkpoint "
                "elsewhere"
            )

    def save(self, name: str, state: dict):
        self._check_held()
        if self._extends is not None:  # the extension's first checkpoint: it now holds the run
            frames, self._extends = self._extends["frames"], None
            os.replace(self.dir / "eval.json", self.dir / f"eval_{frames}.json")
            self._write_config()
        payload = {
            "format": FORMAT,
            "recipe": self.recipe,
            "config": to_dict(self.cfg),
            "logger": _logger_state(self.logger),
            **state,
        }
        save_atomic(payload, self.dir / f"{name}.pt")

    def close(self):
        self.lock.release()


def make_logger(config: dict, directory: Path, state: dict | None = None, *, hparams=True):
    """The torchrl logger of the run `config` (a recipe config as a dict) in `directory`: its
    ``logger.backend``, with its files in ``directory/logs``. A W&B run is named after the
    directory, in ``logger.project``, with the whole config, and with a saved logger `state` (a
    checkpoint's ``"logger"``) it resumes that W&B run; TensorBoard gets the config as hparams
    (unless not `hparams`)."""
    backend = config["logger"]["backend"]
    if backend == "wandb":
        wandb_kwargs = {"project": config["logger"]["project"], "config": config}
        run_id = (state or {}).get("local", {}).get("id")
        if run_id:  # "allow": a run trained offline and never synced goes on under this id
            wandb_kwargs.update(id=run_id, resume="allow")
        logger = get_logger(
            "wandb",
            logger_name=str(directory / "logs"),
            experiment_name=directory.name,
            wandb_kwargs=wandb_kwargs,
        )
        if state:
            logger.load_state_dict(state)  # torchrl's own restore: its step registry
        return logger
    logger = get_logger(backend, logger_name=str(directory), experiment_name="logs")
    if backend == "tensorboard" and hparams:
        logger.log_hparams(_flat(config))
    return logger


def run_logger(checkpoint, log_dir=None):
    """The logger of the training run `checkpoint` belongs to, reopened to log more (an
    evaluation's videos): the same W&B run, its local files (TensorBoard, CSV) beside the run's
    own under ``logs/`` where the checkpoint's directory has them, else under `log_dir` (a
    checkpoint copied alone: its directory is not made a run's). A one-line `ConfigError` before
    any work if the checkpoint carries no logger (an evolution strategy's run logs no curves) or
    a package it needs is missing."""
    from snake_trl.train.config import LoggerConfig

    checkpoint = Path(checkpoint)
    own = (checkpoint.parent / "logs").is_dir()
    log_dir = checkpoint.parent if own or log_dir is None else Path(log_dir)
    ckpt = load_checkpoint(checkpoint)
    settings = ckpt.get("config", {}).get("logger")
    if not isinstance(settings, dict):
        raise ConfigError(
            f"{str(checkpoint)!r} ({ckpt.get('recipe', 'no recipe')}) carries no run logger; "
            "only the training recipes' checkpoints do"
        )
    known = {f.name for f in dataclasses.fields(LoggerConfig)}
    settings = LoggerConfig(**{k: v for k, v in settings.items() if k in known})
    backend = settings.backend  # LoggerConfig has checked that its package is here
    # TensorBoard's add_video imports moviepy.editor (moviepy < 2), or logs nothing, silently
    needs = {"tensorboard": "moviepy.editor", "wandb": "moviepy"}.get(backend)
    if needs and not _importable(needs):
        raise ConfigError(
            f"a video in logger.backend={backend!r} needs {needs}; install it with "
            'pip install "snake-trl[video]"'
        )
    if backend == "csv":  # torchrl's csv video file: a uint8 tensor (its mp4 needs torchcodec)
        return CSVLogger(exp_name="logs", log_dir=str(log_dir), video_format="pt")
    config = {**ckpt["config"], "logger": dataclasses.asdict(settings)}
    return make_logger(config, log_dir, ckpt.get("logger"), hparams=False)


def _importable(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except ImportError:  # a parent package that is missing or fails to import
        return False


def _logger_state(logger) -> dict:
    """torchrl's logger state (the W&B run id, the counters), without the CSV logger's copy of
    every scalar it logged (the CSV files hold them)."""
    state = logger.state_dict()
    state.get("local", {}).pop("scalars", None)
    return state


def _flat(tree: dict, prefix: str = "") -> dict:
    """A nested config as ``{"group.field": value}`` with scalar values (others as text)."""
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict) and value:
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            ok = isinstance(value, (bool, int, float, str))
            out[f"{prefix}{key}"] = value if ok else str(value)
    return out


def _step(line: str) -> int | None:
    step, sep, value = line.partition(",")
    try:
        float(value)
        return int(step) if sep else None
    except ValueError:
        return None


def _unusable(setting: str, value, err: OSError) -> OSError:
    """An `OSError` naming the setting whose path cannot be written: a path a command cannot
    write is ``error: <reason>: <path>`` and exit 1, for a run directory as for an ``--out``."""
    reason = f"{setting}={str(value)!r} cannot be used: {err.strerror or err}"
    return OSError(err.errno, reason, err.filename)


def load_recipe_config(schema: type, recipe: str, argv: list[str]):
    """A recipe's config from ``key=value`` args; with ``resume=path``, the checkpoint's config
    under the new args (its ``logger.run_dir`` only if the args name it again). Returns
    (config, checkpoint or None)."""
    resume = next((a.split("=", 1)[1] for a in reversed(argv) if a.startswith("resume=")), None)
    if resume in ("null", ""):  # resume=null: a new run, as the config field reads it
        resume = None
    if not resume:  # no resume= argument: a config= file may still name a checkpoint
        cfg = parse_config(schema, argv)
        if not cfg.resume:
            return cfg, None
        resume = cfg.resume
    ckpt = load_checkpoint(resume, for_resume=True)
    if ckpt["recipe"] != recipe:
        raise ConfigError(f"resume={resume!r} is a {ckpt['recipe']} checkpoint, not {recipe}")
    base = {**ckpt["config"], "logger": {**ckpt["config"].get("logger", {}), "run_dir": None}}
    cfg = parse_config(schema, argv, base=base)
    cfg.collector.round_up(ckpt["frames"])  # whole batches from where the checkpoint is
    if Run._directory(recipe, cfg)[1]:  # the saved config as today's schema reads it
        saved = to_dict(parse_config(schema, [], base=ckpt["config"]))
        check_same_run(saved, to_dict(cfg), cfg.resume)
    return cfg, ckpt


MAY_CHANGE_IN_PLACE = ("resume", "collector.total_frames", "logger.run_dir", "logger.progress_bar")
"""What a resume in place may change: the budget (it may only grow), where it
was resumed from, and how it shows progress."""


def check_same_run(saved: dict, now: dict, resume: str) -> None:
    """A resume in place continues the same run: every setting but `MAY_CHANGE_IN_PLACE` must
    be the checkpoint's, else a one-line `ConfigError` lists the differences."""
    changed = config_differences(saved, now, MAY_CHANGE_IN_PLACE)
    if now["collector"]["total_frames"] < saved["collector"]["total_frames"]:
        changed.append("collector.total_frames")  # the budget may grow, never shrink
    if changed:
        old, new = dict(config_leaves(saved)), dict(config_leaves(now))
        shown = ", ".join(f"{k}={old.get(k, UNSET)!r} -> {new.get(k, UNSET)!r}" for k in changed)
        raise ConfigError(
            f"resume={resume!r} continues its run in place, and these settings differ from the "
            f"run's: {shown}; accepted: the run's settings with collector.total_frames at least "
            "its own, or logger.run_dir=<a new directory> to branch a new run from it"
        )
