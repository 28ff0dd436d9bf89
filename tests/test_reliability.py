import contextlib
import dataclasses
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import ROOT, merged, run_in_process

from snake_trl import SnakeConfig, SnakeEnv
from snake_trl.infra.rundir import read_scalar
from snake_trl.sim.config import load_preset
from snake_trl.sim.parallel import YieldingParallelEnv
from snake_trl.train.checkpoints import load_checkpoint, save_atomic
from snake_trl.train.collection import make_collector
from snake_trl.train.models import make_models

# Episodes of 16 steps and batches of 128 frames over 2 workers of 4 snakes each end every
# batch on an episode boundary, which is what makes a resumed run bit-identical (see
# test_resume_is_bit_identical).
ALIGNED = [
    "env.preset=paper",
    "env.overrides.num_joints=5",
    "env.overrides.max_episode_steps=16",
    "collector.frames_per_batch=128",
    "env.num_envs=4",
    "loss.epochs=2",
    "loss.mini_batch_size=64",
    "eval.interval_frames=100000",
    "logger.progress_bar=false",
]
ONE_PROCESS = ["env.num_workers=1", "env.num_envs=8"]
ONE_WORKER = merged(*ALIGNED, *ONE_PROCESS)
"""`ALIGNED` collected in the recipe's own process (8 snakes of 16 steps a batch), for the tests
whose subject is not the worker processes."""


def test_save_atomic_survives_a_kill_mid_write(tmp_path, monkeypatch):
    path = tmp_path / "last.pt"
    save_atomic({"frames": 1}, path)

    def dying_write(self, data):
        with open(self, "wb") as handle:
            handle.write(data[: len(data) // 2])
        raise KeyboardInterrupt("killed mid-write")

    monkeypatch.setattr(Path, "write_bytes", dying_write)
    with pytest.raises(KeyboardInterrupt):
        save_atomic({"frames": 2}, path)
    monkeypatch.undo()
    assert torch.load(path, weights_only=True) == {"frames": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["last.pt"], "no temporary file is left"


def test_a_full_disk_during_a_save_is_an_os_error_naming_the_file(tmp_path, monkeypatch):
    """torch's serializer fails with its own RuntimeError once part of a file is written; a
    checkpoint made in memory first fails only as the disk does, named by the file meant."""
    import errno

    path = tmp_path / "last.pt"

    def full(self, data):
        with open(self, "wb") as handle:
            handle.write(data[:10])
        raise OSError(errno.ENOSPC, "No space left on device", str(self))

    monkeypatch.setattr(Path, "write_bytes", full)
    with pytest.raises(OSError, match="No space left on device") as caught:
        save_atomic({"frames": 2}, path)
    assert caught.value.filename == str(path) and not path.exists()


def _ppo(*args):
    """`ppo_snake.py` in this process (the process is not the subject): it must succeed."""
    proc = run_in_process("ppo_snake.py", *args)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


@pytest.mark.slow
def test_resume_is_bit_identical_on_episode_boundaries(tmp_path):
    straight, split = tmp_path / "straight", tmp_path / "split"
    _ppo(*ONE_WORKER, "collector.total_frames=512", f"logger.run_dir={straight}")
    _ppo(*ONE_WORKER, "collector.total_frames=256", f"logger.run_dir={split}")
    _ppo(f"resume={split / 'last.pt'}", "collector.total_frames=512")
    a, b = load_checkpoint(straight / "last.pt"), load_checkpoint(split / "last.pt")
    assert a["frames"] == b["frames"] == 512
    for key, value in a["actor"].items():
        assert torch.equal(value, b["actor"][key]), key
    loss = (read_scalar(d, "losses/loss_critic") for d in (straight, split))
    np.testing.assert_array_equal(*loss)
    # a run stopped during its final evaluation has every frame and no eval.json: resuming it
    # only evaluates, to the same result
    finished = (straight / "eval.json").read_text()
    (straight / "eval.json").unlink()
    _ppo(f"resume={straight / 'last.pt'}")
    assert (straight / "eval.json").read_text() == finished
    assert load_checkpoint(straight / "last.pt")["frames"] == 512
    # a resume of the finished run at its own budget has nothing to do: it says so and leaves
    # every file as it was (it used to repeat the final evaluation and append its log rows)
    files = {p: p.read_bytes() for p in straight.rglob("*") if p.is_file()}
    proc = _ppo(f"resume={straight / 'last.pt'}")
    assert "is finished at its budget, 512 frames; nothing to do" in proc.stdout
    assert {p: p.read_bytes() for p in straight.rglob("*") if p.is_file()} == files
    # ... and one that lost its config.json gets it back from its checkpoint, so a sweep
    # that reads it sees the run finished (it used to fail that run on every re-run)
    saved = json.loads((straight / "config.json").read_text())
    (straight / "config.json").unlink()
    _ppo(f"resume={straight / 'last.pt'}")
    restored = json.loads((straight / "config.json").read_text())
    from snake_trl.infra.rundir import config_differences

    # the same run: it may differ only in where it was resumed from and how the run was named
    assert config_differences(saved, restored, ("resume", "logger.run_dir")) == []


@pytest.mark.slow
def test_a_run_that_collects_during_its_update_stops_on_ctrl_c_and_resumes_bit_identical(tmp_path):
    """With collector.policy_lag=1 a batch is in flight at every checkpoint: Ctrl-C waits for it
    and drops it, and the resumed run collects it again with the weights it was collected with
    (the checkpoint's ``lagged_actor``)."""
    straight, split = tmp_path / "straight", tmp_path / "split"
    lag = ["collector.policy_lag=1", "collector.total_frames=768"]
    _ppo(*ALIGNED, *lag, f"logger.run_dir={straight}")  # the signal is the subprocess's
    proc, out, err, _ = signal_at_first_checkpoint(split, signal.SIGINT, *lag)
    assert proc.returncode == 130, err[-2000:]
    stopped = load_checkpoint(split / "last.pt")
    assert "lagged_actor" in stopped and 0 < stopped["frames"] < 768
    _ppo(f"resume={split / 'last.pt'}")
    a, b = load_checkpoint(straight / "last.pt"), load_checkpoint(split / "last.pt")
    assert a["frames"] == b["frames"] == 768
    for key, value in a["actor"].items():
        assert torch.equal(value, b["actor"][key]), key
    loss = [read_scalar(d, "losses/loss_critic") for d in (straight, split)]
    np.testing.assert_array_equal(*loss)


def start_ppo(run_dir, *args) -> subprocess.Popen:
    """ppo_snake.py with the `ALIGNED` settings and `args` into `run_dir`, in the background
    (stdout unbuffered, so its lines can be waited for), with SIGHUP at its default as a
    terminal starts a command (a suite run under ``nohup`` would pass its ignore on)."""
    return subprocess.Popen(
        [sys.executable, str(ROOT / "recipes" / "ppo_snake.py")]
        + merged(*ALIGNED, *args, f"logger.run_dir={run_dir}"),
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
        preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_DFL),
    )


def wait_for_checkpoint(proc, run_dir, seconds=120) -> None:
    deadline = time.monotonic() + seconds
    while not (run_dir / "last.pt").exists():
        assert proc.poll() is None, proc.stderr.read()[-2000:]
        assert time.monotonic() < deadline, f"no checkpoint within {seconds} s"
        time.sleep(0.2)


def signal_at_first_checkpoint(run_dir, sig, *args, delay=0.0):
    """Start ppo_snake.py into `run_dir`, send `sig` `delay` seconds after its first
    ``last.pt``; (the process, its stdout, its stderr, seconds from the signal to its end)."""
    proc = start_ppo(run_dir, *args)
    try:
        wait_for_checkpoint(proc, run_dir)
        time.sleep(delay)
        proc.send_signal(sig)
        sent = time.monotonic()
        out, err = proc.communicate(timeout=60)
        return proc, out, err, time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGHUP])
def test_signal_writes_a_checkpoint_and_exits_cleanly(tmp_path, sig):
    run_dir = tmp_path / "run"
    proc, out, err, _ = signal_at_first_checkpoint(
        run_dir, sig, *ONE_PROCESS, "collector.total_frames=1000000"
    )
    assert proc.returncode == 130, err[-2000:]
    assert "resume with resume=" in out
    ckpt = load_checkpoint(run_dir / "last.pt")
    assert 0 < ckpt["frames"] < 1_000_000
    assert not list(run_dir.glob(".*.tmp*")), "no half-written file is left behind"


def _worker_sigint(queue, creator):
    from snake_trl.train.collection import _worker_env

    _worker_env(SnakeConfig(num_joints=5), None, creator).close()
    queue.put(signal.getsignal(signal.SIGINT) is signal.SIG_IGN)


def test_a_collector_worker_ignores_ctrl_c_but_the_process_that_builds_its_env_does_not():
    import multiprocessing

    from snake_trl.train.collection import _worker_env

    before = signal.getsignal(signal.SIGINT)
    _worker_env(SnakeConfig(num_joints=5), None, os.getpid()).close()  # in the creating process
    assert signal.getsignal(signal.SIGINT) is before, "the caller's Ctrl-C is left alone"
    context = multiprocessing.get_context("spawn")
    queue = context.Queue()
    worker = context.Process(target=_worker_sigint, args=(queue, os.getpid()))
    worker.start()
    try:
        assert queue.get(timeout=120) is True, "a worker process ignores the terminal's Ctrl-C"
    finally:
        worker.join(30)


@pytest.mark.slow
def test_a_signal_during_the_final_evaluation_stops_it_within_seconds(tmp_path):
    run_dir = tmp_path / "run"
    proc, out, err, waited = signal_at_first_checkpoint(
        run_dir,
        signal.SIGTERM,
        *ONE_PROCESS,
        "collector.total_frames=128",  # one batch: its last.pt starts the final evaluation
        "eval.final_episodes=1000",  # 16000 steps: a minute or so of evaluation
        delay=2.0,
    )
    assert proc.returncode == 130, err[-2000:]
    assert waited < 10, f"the evaluation went on for {waited:.0f} s after SIGTERM"
    assert "during the final evaluation" in out and "resume with resume=" in out
    assert not (run_dir / "eval.json").exists()
    assert load_checkpoint(run_dir / "last.pt")["frames"] == 128


@pytest.mark.slow
def test_dead_parallel_worker_is_an_error_not_a_hang():
    env = YieldingParallelEnv(2, partial(SnakeEnv, 5, seed=0))
    try:
        td = env.reset()
        os.kill(env._workers[0].pid, signal.SIGKILL)
        env._workers[0].join(10)
        td["action"] = torch.full((2, 1), 0.5)
        start = time.monotonic()
        with pytest.raises(RuntimeError, match=r"worker 0 .*(dead|exit code -9)"):
            env.step(td)
        assert time.monotonic() - start < 30
    finally:
        with contextlib.suppress(RuntimeError):  # closing reports the dead worker again
            env.close(raise_if_closed=False)


@pytest.mark.slow
def test_dead_collector_worker_is_an_error_not_a_hang():
    """The recipes' multi-process collector reports a killed worker at the next batch."""
    config = SnakeConfig(**{**load_preset("paper"), "num_joints": 5, "max_episode_steps": 50})
    actor, _ = make_models(config)
    collector = make_collector(config, 0, actor, 100, 100_000, num_workers=2)
    try:
        batches = iter(collector)
        next(batches)
        os.kill(collector.procs[0].pid, signal.SIGKILL)
        collector.procs[0].join(10)
        start = time.monotonic()
        with pytest.raises(RuntimeError, match=r"worker 0 \(exit code -9\)"):
            next(batches)
        assert time.monotonic() - start < 30
    finally:
        with contextlib.suppress(RuntimeError):
            collector.shutdown()


FAULTS = {
    "non-finite": lambda positions: positions * float("nan"),
    "left the plane": lambda positions: positions + [0.0, 0.0, 3.0],
}


def _inject_fault_at(env, step, fault="non-finite"):
    """Make the simulation report a broken state after its `step`-th step."""
    core = env.batch
    real, calls = core._link_states, {"n": 0}

    def link_states(index):
        positions, yaws = real(index)
        calls["n"] += 1
        if calls["n"] == step + 1:  # reset reads the links once before the first step
            positions = FAULTS[fault](positions)
        return positions, yaws

    core._link_states = link_states


@pytest.mark.parametrize("fault", list(FAULTS))
def test_physics_fault_ends_the_episode_flagged_and_the_rollout_goes_on(make_env, fault):
    env = make_env(5, seed=0, max_episode_steps=20)
    _inject_fault_at(env, 4, fault)
    td = env.rollout(30, break_when_any_done=False)
    fault = td["next", "physics_fault"].squeeze(-1)
    assert fault.nonzero().flatten().tolist() == [3]
    assert td["next", "terminated"][3].item() and td["next", "reward"][3].item() == 0.0
    assert torch.equal(td["next", "observation"][3], td["next", "observation"][2])
    assert torch.isfinite(td["next", "observation"]).all(), "no NaN reaches the policy"
    # the env reset after the fault and ran a whole new episode to its time limit
    assert td["next", "truncated"][23].item() and td["next", "sim_time_s"][23].item() > 0.6


def test_physics_fault_is_not_a_reached_target(make_env):
    from snake_trl import evaluate, serpenoid_policy

    env = make_env(5, seed=0)
    _inject_fault_at(env, 10)
    (metrics,) = evaluate(env, serpenoid_policy(env))
    assert metrics["episode_steps"] == 10 and not metrics["reached"]


# -- round two: runs are never overwritten, diverged models never saved ------------------------
def ppo_config(*args):
    from test_config import PPO

    from snake_trl.train.parsing import parse_config

    return parse_config(PPO, list(args))


def tiny_trainer(tmp_path, **kwargs_overrides):
    """A Trainer on a 5-joint env, and an in-process collector of 2 batches of 128 frames."""
    from snake_trl.train.loop import Recipe, Trainer

    cfg = ppo_config(
        *ALIGNED,
        "collector.total_frames=256",
        "env.num_workers=1",
        f"logger.run_dir={tmp_path / 'run'}",
    )
    config = dataclasses.replace(cfg.env.snake(), **kwargs_overrides)
    actor, critic = make_models(config)
    models = {"actor": actor, "critic": critic}
    trainer = Trainer(Recipe("ppo_snake", "PPO"), cfg, config, models, {}, None)
    return trainer, make_collector(config, 0, actor, 128, 256, 1, num_envs=cfg.env.num_envs)


@pytest.mark.parametrize("diverges", [1, 2])
def test_a_diverged_update_stops_the_run_and_keeps_the_last_good_checkpoint(tmp_path, diverges):
    from snake_trl.errors import TrainingError

    trainer, collector = tiny_trainer(tmp_path)
    updates = []

    def update(data):
        updates.append(data.numel())
        if len(updates) == diverges:  # what optim.lr=inf did: every weight NaN
            with torch.no_grad():
                for p in trainer.actor.parameters():
                    p.fill_(float("nan"))
            return {"loss_objective": float("nan"), "kl_approx": 0.0}
        return {"loss_objective": 0.1}

    kept = "last.pt still holds" if diverges == 2 else "nothing is saved yet"
    with pytest.raises(
        TrainingError,
        match=rf"the update after frame {128 * (diverges - 1)} diverged \(loss_objective="
        rf"nan; \d+ of \d+ actor tensors not finite\); {kept}",
    ):
        trainer.train(collector, update)
    if diverges == 1:
        assert not (tmp_path / "run" / "last.pt").exists()
        return
    ckpt = load_checkpoint(tmp_path / "run" / "last.pt")
    assert ckpt["frames"] == 128
    assert all(torch.isfinite(t).all() for t in ckpt["actor"].values())
    assert not (tmp_path / "run" / "run.lock").exists(), "the run released its lock"


def test_a_run_whose_episodes_mostly_fault_stops_with_a_clear_error(tmp_path, monkeypatch):
    from snake_trl.errors import TrainingError
    from snake_trl.sim.batch import SnakeBatch

    monkeypatch.setattr(SnakeBatch, "_faulty", lambda self, positions, *_: positions[:, 0, 0] < 1e9)
    trainer, collector = tiny_trainer(tmp_path)
    with pytest.raises(
        TrainingError,
        match=r"128 of the 128 episodes that ended in frames 0-128 "
        "were physics faults",
    ):
        trainer.train(collector, lambda data: {"loss_objective": 0.0})
    assert not (tmp_path / "run" / "last.pt").exists(), "nothing learned from faults is saved"


def fake_finished_run(directory):
    import zipfile

    directory.mkdir(parents=True)
    (directory / "config.json").write_text("{}")
    for name in ("last.pt", "best.pt"):  # intact archives, as checkpoints are
        with zipfile.ZipFile(directory / name, "w") as archive:
            archive.writestr("weights", "weights")
    (directory / "eval.json").write_text('{"frames": 256, "summary": {}}')
    return {p.name: p.read_bytes() for p in directory.iterdir()}


def test_a_run_stopped_before_its_first_checkpoint_starts_anew_in_its_directory(tmp_path, capsys):
    from snake_trl.train.run import Run

    stopped = tmp_path / "stopped"  # what a run Ctrl-C'd in its first batch leaves
    (stopped / "logs/scalars").mkdir(parents=True)
    (stopped / "config.json").write_text("{}")
    (stopped / "logs/scalars/stale.csv").write_text("1,2\n")
    run = Run("ppo_snake", ppo_config("seed=1", f"logger.run_dir={stopped}"))
    try:
        assert "saved no checkpoint: it starts anew" in capsys.readouterr().out
        assert not (stopped / "logs/scalars/stale.csv").exists(), "the old run's rows cleared"
        assert json.loads((stopped / "config.json").read_text())["seed"] == 1
    finally:
        run.close()


def test_a_new_run_refuses_a_directory_that_holds_a_run(tmp_path):
    from snake_trl.errors import ConfigError
    from snake_trl.train.run import Run

    before = fake_finished_run(tmp_path / "done")
    cfg = ppo_config("seed=1", f"logger.run_dir={tmp_path / 'done'}")
    with pytest.raises(
        ConfigError,
        match=r"already holds a run \(config.json, last.pt, best.pt, "
        r"eval.json\); choose a new directory, or continue that run with resume=",
    ):
        Run("ppo_snake", cfg)
    assert {p.name: p.read_bytes() for p in (tmp_path / "done").iterdir()} == before


def test_a_resume_from_best_pt_branches_and_leaves_the_run_alone(tmp_path):
    from snake_trl.train.run import Run

    before = fake_finished_run(tmp_path / "done")
    cfg = ppo_config(f"resume={tmp_path / 'done' / 'best.pt'}", f"logger.run_root={tmp_path}")
    run = Run("ppo_snake", cfg)
    run.close()
    assert run.dir.parent == tmp_path and run.dir.name.startswith("ppo_snake__paper__0__")
    assert not run.in_place
    assert {p.name: p.read_bytes() for p in (tmp_path / "done").iterdir()} == before
    # its last.pt continues the run in place; another run_dir branches into that directory
    cfg = ppo_config(f"resume={tmp_path / 'done' / 'last.pt'}")
    assert Run._directory("ppo_snake", cfg) == (tmp_path / "done", True)
    cfg = ppo_config(f"resume={tmp_path / 'done' / 'last.pt'}", f"logger.run_dir={tmp_path / 'b'}")
    assert Run._directory("ppo_snake", cfg) == (tmp_path / "b", False)


def test_a_directory_in_use_is_refused_with_its_owner(tmp_path):
    from snake_trl.errors import ConfigError
    from snake_trl.infra.lock import RunLock
    from snake_trl.train.run import Run

    (tmp_path / "run").mkdir()
    held = RunLock(tmp_path / "run").acquire()  # another sweep or recipe holds it
    with pytest.raises(ConfigError, match=rf"is in use by pid {os.getpid()} on host"):
        Run("ppo_snake", ppo_config(f"logger.run_dir={tmp_path / 'run'}"))
    held.release()


def test_a_run_directory_inside_another_run_is_refused(tmp_path):
    """A branch into a run's own ``logs/`` would have its CSV rows cut by that run's next resume
    (which trims every CSV under it to its checkpoint)."""
    from snake_trl.errors import ConfigError
    from snake_trl.train.run import Run

    outer = tmp_path / "run"
    (outer / "logs").mkdir(parents=True)
    (outer / "config.json").write_text("{}")
    with pytest.raises(ConfigError, match="lies inside the run directory .*run'; accepted: a "):
        Run("ppo_snake", ppo_config(f"logger.run_dir={outer / 'logs' / 'branch'}"))
    assert not (outer / "logs" / "branch").exists()


def test_a_run_directory_that_holds_runs_is_refused(tmp_path):
    """A sweep's folder as one run's directory would put that run's files beside its runs'."""
    from snake_trl.errors import ConfigError
    from snake_trl.train.run import Run

    (tmp_path / "sweep" / "seed0" / "logs").mkdir(parents=True)
    (tmp_path / "sweep" / "seed0" / "config.json").write_text("{}")
    with pytest.raises(ConfigError, match="holds the run directory .*seed0'; accepted: a dir"):
        Run("ppo_snake", ppo_config(f"logger.run_dir={tmp_path / 'sweep'}"))
    assert not (tmp_path / "sweep" / "config.json").exists()


@pytest.mark.parametrize("where", ["a file", "under a file", "a long name"])
def test_an_unusable_run_dir_is_a_one_line_error(tmp_path, where):
    """A run directory a file stands in the way of is refused as the config is read (exit 2,
    as a command's ``--out`` under a file is); one that fails when it is made is an `OSError`
    naming the setting (``error: <reason>: <path>``, exit 1, as any write that fails)."""
    from snake_trl.errors import ConfigError
    from snake_trl.train.run import Run

    (tmp_path / "file").write_text("x")
    run_dir = {
        "a file": tmp_path / "file",
        "under a file": tmp_path / "file" / "run",
        "a long name": tmp_path / ("r" * 300),
    }[where]
    if where == "a long name":
        with pytest.raises(OSError, match=r"logger.run_dir=.* cannot be used: ") as err:
            Run("ppo_snake", ppo_config(f"logger.run_dir={run_dir}"))
        assert "\n" not in str(err.value) and err.value.filename
        return
    with pytest.raises(ConfigError, match=r"logger.run_dir=.* cannot be a folder: .*file' is a"):
        ppo_config(f"logger.run_dir={run_dir}")
    with pytest.raises(ConfigError, match=r"logger.run_root=.* cannot be a folder: "):
        ppo_config(f"logger.run_root={run_dir}")  # the setting given is the one named


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"", "is empty (0 bytes)"),
        (b"not a checkpoint", "is not readable as a torch checkpoint (UnpicklingError"),
        (None, "is not a snake_trl recipe checkpoint (missing: best_score, config, critic"),
    ],
)
def test_a_bad_checkpoint_says_what_is_wrong(tmp_path, content, message):
    from snake_trl.errors import ConfigError

    path = tmp_path / "last.pt"
    if content is None:
        save_atomic({"actor": {}, "env_kwargs": {}}, path)  # no recipe, no training state
    else:
        path.write_bytes(content)
    with pytest.raises(ConfigError, match=re.escape(message)):
        load_checkpoint(path, for_resume=True)


def test_a_resume_in_place_drops_the_log_rows_past_its_checkpoint(tmp_path):
    """Killed after logging a batch but before its last.pt: the resumed run logs it again."""
    from snake_trl.train.run import Run

    scalars = tmp_path / "run" / "logs" / "scalars"
    scalars.mkdir(parents=True)
    (scalars / "train" / "episode_return.csv").parent.mkdir()
    (scalars / "train" / "episode_return.csv").write_text("128,1.0\n256,2.0\n384,3.0\n")
    (scalars / "losses_loss.csv").write_text("128,0.5\n256,0.25\n38")  # cut off mid-write
    (tmp_path / "run" / "last.pt").write_text("a checkpoint at 256 frames")
    run = Run("ppo_snake", ppo_config(f"resume={tmp_path / 'run' / 'last.pt'}"), frames=256)
    run.close()
    assert run.in_place
    assert (scalars / "train" / "episode_return.csv").read_text() == "128,1.0\n256,2.0\n"
    assert (scalars / "losses_loss.csv").read_text() == "128,0.5\n256,0.25\n"


def test_a_few_faults_among_long_healthy_episodes_do_not_stop_a_run():
    from snake_trl.errors import TrainingError
    from snake_trl.train.loop import _check_faults

    few = [{"physics_fault": True}] * 3 + [{"physics_fault": False}]
    _check_faults(few, 0, 2000, SnakeConfig())  # 3 faults in 2000 frames: rare, the run goes on
    with pytest.raises(TrainingError, match="30 of the 31 episodes"):
        _check_faults(
            [{"physics_fault": True}] * 30 + [{"physics_fault": False}], 0, 2000, SnakeConfig()
        )


def test_the_trainer_needs_an_actor_and_model_names_that_are_not_checkpoint_keys(tmp_path):
    from snake_trl.train.loop import Recipe, Trainer

    cfg = ppo_config(*ALIGNED, f"logger.run_dir={tmp_path / 'run'}")
    critic = torch.nn.Linear(1, 1)
    for models in ({"critic": critic}, {"actor": critic, "frames": critic}):
        with pytest.raises(ValueError, match=r"must include the 'actor'.*none of \['best_score'"):
            Trainer(Recipe("ppo_snake", "PPO"), cfg, SnakeConfig(), models, {}, None)
    assert not (tmp_path / "run").exists(), "a refused Trainer touches no directory"


def test_records_without_a_label_take_their_recipe_s():
    from snake_trl.train.checkpoints import run_label

    assert run_label({"recipe": "trpo_snake", "label": "TRPO (ours)"}) == "TRPO (ours)"
    assert run_label({"recipe": "trpo_snake"}) == "TRPO", "written before labels were kept"
    assert run_label({"recipe": "my_recipe"}) == "my_recipe"


@pytest.mark.parametrize(
    ("args", "shown"),
    [
        (["env.overrides.motor_force=5.0"], "env.overrides.motor_force='(unset)' -> 5.0"),
        (["seed=7"], "seed=0 -> 7"),
        (["collector.frames_per_batch=4000"], "collector.frames_per_batch=2000 -> 4000"),
        (["objective.name=speed_constrained"], "objective.name='paper' -> 'speed_constrained'"),
        (["collector.total_frames=50000"], "collector.total_frames=100000 -> 50000"),
    ],
)
def test_a_resume_in_place_with_other_settings_is_refused_with_the_differences(args, shown):
    from snake_trl.errors import ConfigError
    from snake_trl.train.parsing import to_dict
    from snake_trl.train.run import check_same_run

    saved = to_dict(ppo_config())
    with pytest.raises(ConfigError, match="continues its run in place") as err:
        check_same_run(saved, to_dict(ppo_config(*args)), "run/last.pt")
    assert shown in str(err.value) and "logger.run_dir=<a new directory>" in str(err.value)
    # the budget may grow, and progress and the resume path may change
    more = ppo_config("collector.total_frames=200000", "logger.progress_bar=false", "resume=x")
    check_same_run(saved, to_dict(more), "run/last.pt")


def test_an_extension_leaves_the_finished_run_whole_until_its_first_checkpoint(tmp_path):
    from snake_trl.infra.rundir import finished_run
    from snake_trl.train.run import Run

    before = fake_finished_run(tmp_path / "done")  # 256 frames, evaluated
    cfg = ppo_config(f"resume={tmp_path / 'done' / 'last.pt'}", "collector.total_frames=4000")
    run = Run("ppo_snake", cfg, frames=256)
    try:
        # a failure before the extension's first checkpoint leaves the run as it was: finished
        files = {p.name: p.read_bytes() for p in run.dir.iterdir() if p.name in before}
        assert files == before
        assert finished_run(run.dir)
        run.save("last", {"frames": 2000})
        assert json.loads((run.dir / "eval_256.json").read_text())["frames"] == 256
        assert not (run.dir / "eval.json").exists()
        assert (
            json.loads((run.dir / "config.json").read_text())["collector"]["total_frames"] == 4000
        )
    finally:
        run.close()


def test_a_checkpoint_of_another_format_or_network_is_one_line_error(tmp_path):
    import torch

    from snake_trl import SnakeConfig
    from snake_trl.errors import ConfigError
    from snake_trl.train.checkpoints import FORMAT, load_policy, save_atomic
    from snake_trl.train.models import make_models

    cfg = SnakeConfig(num_joints=5)
    actor, _ = make_models(cfg)
    path = tmp_path / "last.pt"
    save_atomic(
        {"format": FORMAT + 1, "actor": actor.state_dict(), "env_kwargs": cfg.to_dict()}, path
    )
    with pytest.raises(ConfigError, match=f"format={FORMAT + 1} .int.; this snake_trl reads"):
        load_policy(path)
    save_atomic({"format": str(FORMAT), "actor": actor.state_dict(), "env_kwargs": {}}, path)
    with pytest.raises(ConfigError, match=f"format='{FORMAT}' .str.; .* reads format {FORMAT} .an"):
        load_policy(path)
    state = actor.state_dict()
    key = next(k for k in state if k.endswith("weight"))
    state[key] = torch.zeros(3, 3)  # a tensor of another shape
    state["extra.weight"] = torch.zeros(1)
    save_atomic({"actor": state, "env_kwargs": cfg.to_dict()}, path)  # no format: format 1
    with pytest.raises(ConfigError, match="its actor does not fit") as err:
        load_policy(path)
    message = str(err.value)
    assert "\n" not in message and "size mismatch" in message and "extra.weight" in message


def test_a_full_disk_or_a_path_that_is_a_file_is_one_line_error(tmp_path, capsys):
    import errno

    from snake_trl.recipes import evaluate

    from snake_trl.cli import run_recipe

    def full(argv):
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "last.pt"))

    with pytest.raises(SystemExit) as exit_:
        run_recipe(full, [])
    assert exit_.value.code == 1
    assert capsys.readouterr().err == f"error: No space left on device: {tmp_path / 'last.pt'}\n"

    afile = tmp_path / "afile"
    afile.write_text("")
    ckpt = Path(__file__).parents[1] / "artifacts/energy_saving/best/last.pt"
    with pytest.raises(SystemExit) as exit_:  # refused by its type, before any work
        run_recipe(evaluate.main, [str(ckpt), "--out", str(afile), "--video", "none"])
    assert exit_.value.code == 2
    assert capsys.readouterr().err.strip().endswith("is a file; accepted: a directory")
    with pytest.raises(SystemExit) as exit_:  # under a file: refused by its type too
        run_recipe(evaluate.main, [str(ckpt), "--out", str(afile / "sub"), "--video", "none"])
    assert exit_.value.code == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert f"lies under the file {str(afile)!r}; accepted: a path whose folders are" in last


def test_every_env_argument_check_is_a_config_error_so_recipes_print_one_line():
    from snake_trl import SnakeConfig, SnakeEnv
    from snake_trl.errors import ConfigError

    for bad in ({"reset_noise": math.nan}, {"num_joints": 1}, {"action_mode": "fly"}):
        with pytest.raises(ConfigError):
            SnakeConfig(**bad)
    with pytest.raises(ConfigError, match="num_envs=0 is out of range"):
        SnakeEnv(num_envs=0)


def test_the_committed_energy_saving_gait_replays_its_held_out_scores():
    """`artifacts/energy_saving/best/` is replayable from any start: its first held-out start,
    played through the public `load_policy` / `load_env`, gives the committed episode."""
    import json

    import snake_trl
    from snake_trl.studies.matched import HELD_OUT_STARTS

    best = Path(__file__).parents[1] / "artifacts/energy_saving/best"
    (committed, *_) = json.loads((best / "scores.json").read_text())["held_out_episodes"]
    env = snake_trl.load_env(best / "last.pt", reset_noise=0.05, seed=HELD_OUT_STARTS[0])
    (episode,) = snake_trl.evaluate(env, snake_trl.load_policy(best / "last.pt"))
    env.close()
    assert episode["reached"] and committed["reached"]
    # bit for bit on the machine that scored it; elsewhere within the drift replay_check
    # measures for learned episodes (up to about 3% on a mean, more on one episode)
    for key in ("time_to_target_s", "mean_abs_power_w", "cost_of_transport"):
        assert episode[key] == pytest.approx(committed[key], rel=0.05), key


@pytest.mark.parametrize("label", ["../../escape", "/tmp/abs", "..", "", "a/b\\c"])
def test_a_label_that_becomes_a_file_name_stays_in_its_folder(label, tmp_path):
    from snake_trl.infra.files import file_name

    name = file_name(label)
    assert "/" not in name and "\\" not in name and not name.startswith(".") and name
    assert (tmp_path / name).resolve().parent == tmp_path.resolve()
    assert file_name("PPO") == "PPO" and file_name("es feedback") == "es_feedback"
    assert file_name("x" * 400) == "x" * 100, (
        "a long label is cut to a name every file system takes"
    )


def test_a_torn_cache_is_made_again_not_a_traceback(tmp_path, monkeypatch):
    """Every cache is read by `read_json_object`: a torn one (a kill mid-write) is recomputed."""
    from snake_trl.recipes import baselines

    from snake_trl.infra.files import cached_json, read_json_object
    from snake_trl.sim.keys import GAIT_METRICS

    torn = tmp_path / "torn.json"
    torn.write_text('{"key": {"a": 1}, "episodes": [')
    assert read_json_object(torn) is None and read_json_object(tmp_path / "none.json") is None
    (tmp_path / "list.json").write_text("[1, 2]")
    assert read_json_object(tmp_path / "list.json") is None
    assert cached_json(torn, {"a": 1}, lambda: [7], "episodes") == [7]
    assert read_json_object(torn)["episodes"] == [7]
    # the baselines' gait files: a torn one is played again
    gait = {"amplitude": 0.2, "omega": 0.48, "phase_offset": 0.4}
    path = tmp_path / f"{baselines.gait_name('pick', 5, gait)}.json"
    path.write_text('{"starts": 2, "reset_noise": 0.0')
    episode = {"reached": True, **dict.fromkeys(GAIT_METRICS, 1.0)}
    monkeypatch.setattr(baselines, "serpenoid_starts", lambda *a, **k: [episode] * 2)
    data = baselines.play(("pick", 5, gait, 2, tmp_path))
    assert len(data["episodes"]) == 2 and read_json_object(path)["starts"] == 2


@pytest.mark.slow
def test_a_signal_stops_a_long_update_between_minibatches(tmp_path):
    """An update of 1000 epochs would hold a stop for minutes; the recipes check for a signal
    between minibatches, drop the update and exit 130 (last.pt, if any, is the run before it)."""
    run_dir = tmp_path / "run"
    long = ["loss.epochs=1000", "loss.mini_batch_size=16"]  # an update of 8000 steps
    proc = start_ppo(run_dir, *long, "env.num_workers=1", "env.num_envs=8")
    try:
        while not proc.stdout.readline().startswith("horizon:"):  # its signal handler is set
            assert proc.poll() is None, proc.stderr.read()[-2000:]
        time.sleep(8)  # past its first batch's collection (128 frames), in an update
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err[-2000:]
    (frame,) = re.findall(r"stopped by signal SIGTERM during the update after frame (\d+)", out)
    if int(frame) == 0:  # in the first update: nothing had finished
        assert "nothing is saved" in out and not (run_dir / "last.pt").exists()
    else:  # a later one (an idle machine ends the first 1000 epochs in seconds)
        assert load_checkpoint(run_dir / "last.pt")["frames"] == int(frame)


@pytest.mark.slow
def test_a_signal_stops_a_long_collection_at_once(tmp_path):
    """A batch of 40000 frames holds a minute or more of collection; a signal while it is
    collected drops the batch and exits 130 within seconds, saying how to go on."""
    run_dir = tmp_path / "run"
    big = ["env.num_workers=1", "collector.frames_per_batch=40000", "loss.mini_batch_size=64"]
    proc = start_ppo(run_dir, *big, "collector.total_frames=40000")
    try:
        while not proc.stdout.readline().startswith("horizon:"):  # its signal handler is set
            assert proc.poll() is None, proc.stderr.read()[-2000:]
        time.sleep(2)
        proc.send_signal(signal.SIGINT)
        sent = time.monotonic()
        out, err = proc.communicate(timeout=60)
        waited = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err[-2000:]
    assert waited < 15, f"the collection went on for {waited:.0f} s after SIGINT"
    assert "stopped by signal SIGINT while a batch was collected" in out
    assert "start the run again" in out and not (run_dir / "last.pt").exists()


@pytest.mark.slow
def test_a_branch_of_another_batch_size_saves_the_budget_it_trains_to(tmp_path):
    base = tmp_path / "base"
    _ppo(*ONE_WORKER, "collector.total_frames=128", f"logger.run_dir={base}")
    branch = tmp_path / "branch"
    settings = ["collector.frames_per_batch=96", "loss.mini_batch_size=48"]
    settings.append("collector.total_frames=300")
    proc = _ppo(f"resume={base / 'last.pt'}", f"logger.run_dir={branch}", *settings)
    assert (
        "rounded up to 320, 2 whole batches of 96 from the checkpoint's 128 frames" in proc.stderr
    )
    assert json.loads((branch / "config.json").read_text())["collector"]["total_frames"] == 320
    assert load_checkpoint(branch / "last.pt")["frames"] == 320
    # ... so the branch resumes with its own settings: finished, nothing to do
    again = _ppo(f"resume={branch / 'last.pt'}")
    assert "is finished at its budget, 320 frames" in again.stdout


@pytest.mark.slow
@pytest.mark.parametrize("how", ["deleted", "moved"])
def test_a_run_whose_directory_is_deleted_under_it_stops_and_says_so(tmp_path, how):
    import shutil

    run_dir = tmp_path / "run"
    proc = start_ppo(run_dir, "collector.total_frames=100000")
    try:
        wait_for_checkpoint(proc, run_dir)
        if how == "deleted":  # a file the run writes meanwhile fails one pass: delete it again
            for _ in range(20):
                shutil.rmtree(run_dir, ignore_errors=True)
                if not run_dir.exists():
                    break
        else:  # the run writes nothing more at its old path, not even its logs
            run_dir.rename(tmp_path / "elsewhere")
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, err[-2000:]
    # at its next checkpoint it finds its files gone (the lock, the config or both, as the move or
    # deletion lands between its two checks); deleted during a save, that save fails
    said = ("while the run trained (moved or deleted by hand?)", "No such file or directory")
    assert any(s in err for s in said) and len(err.strip().splitlines()) <= 2, err[-2000:]
    assert not run_dir.exists()
