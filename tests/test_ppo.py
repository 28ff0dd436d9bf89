import json
import shutil
import sys
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from conftest import ROOT, run_in_process, run_script
from tensordict import TensorDict
from torch import nn
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import ValueOperator
from torchrl.objectives.value import GAE

from snake_trl import SnakeConfig, SnakeEnv, evaluate
from snake_trl.infra.rundir import read_scalar
from snake_trl.sim.keys import EPISODE_KEYS
from snake_trl.train.checkpoints import load_checkpoint, load_env, load_policy
from snake_trl.train.models import make_models

TINY = [  # one worker: the collector in the test process, where workers are not the subject
    "env.preset=paper",
    "env.num_workers=1",
    "env.overrides.num_joints=5",
    "env.overrides.max_episode_steps=30",
    "collector.frames_per_batch=128",
    "env.num_envs=4",
    "loss.epochs=2",
    "loss.mini_batch_size=64",
    "eval.interval_frames=256",
    "logger.progress_bar=false",
]


def run_recipe(*args, check=True):
    """`ppo_snake.py` in this process, as the command runs it (the process is not the subject
    here: a subprocess would only add torch's start)."""
    proc = run_in_process("ppo_snake.py", *args)
    if check and proc.returncode != 0:
        raise AssertionError(f"ppo_snake.py failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    return proc


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("ppo") / "run"
    run_recipe(*TINY, "collector.total_frames=256", f"logger.run_dir={run_dir}")
    return run_dir


@pytest.mark.slow
def test_recipe_writes_run_directory(tiny_run):
    for name in ("config.json", "last.pt", "best.pt", "eval.json"):
        assert (tiny_run / name).is_file(), name
    config = json.loads((tiny_run / "config.json").read_text())
    assert config["loss"]["gamma"] == 0.95 and config["env"]["preset"] == "paper"
    final = json.loads((tiny_run / "eval.json").read_text())
    assert final["frames"] == 256 and "mean_abs_power_w" in final["summary"]
    assert (final["recipe"], final["label"]) == ("ppo_snake", "PPO"), "as the recipe declares"
    ckpt = load_checkpoint(tiny_run / "last.pt")
    assert (ckpt["recipe"], ckpt["label"]) == ("ppo_snake", "PPO")
    assert set(ckpt) >= {"actor", "critic"}, "every model the recipe gave the Trainer"


@pytest.mark.slow
def test_recipe_logs_every_metric(tiny_run):
    for key in EPISODE_KEYS:
        assert len(read_scalar(tiny_run, f"train/{key}")), key
    lengths = [v for _, v in read_scalar(tiny_run, "train/episode_steps")]
    assert all(v <= 30 for v in lengths), "episodes end at the time limit"
    for key in (
        "loss_objective",
        "loss_critic",
        "kl_approx",
        "clip_fraction",
        "explained_variance",
    ):
        assert len(read_scalar(tiny_run, f"losses/{key}")), key
    assert read_scalar(tiny_run, "charts/frames_per_s")[0][1] > 0
    assert len(read_scalar(tiny_run, "eval/mean_abs_power_w"))


@pytest.mark.slow
def test_resume_continues_frames(tiny_run, tmp_path):
    # resume a copy, so the module's run stays as it was
    copy = tmp_path / "run"
    copy.mkdir()
    for name in ("last.pt", "config.json"):
        (copy / name).write_bytes((tiny_run / name).read_bytes())
    run_recipe(f"resume={copy / 'last.pt'}", "collector.total_frames=512")
    ckpt = load_checkpoint(copy / "last.pt")
    assert ckpt["frames"] == 512
    steps = [s for s, _ in read_scalar(copy, "losses/loss_critic")]
    assert steps == [384, 512], "the frame count continues from the checkpoint's 256"
    before = load_checkpoint(tiny_run / "last.pt")
    assert not torch.equal(
        ckpt["actor"]["module.0.module.0.0.weight"], before["actor"]["module.0.module.0.0.weight"]
    )


@pytest.mark.slow
def test_same_seed_same_training_curve(tiny_run, tmp_path):
    run_recipe(*TINY, "collector.total_frames=256", f"logger.run_dir={tmp_path / 'again'}")
    run_recipe(*TINY, "collector.total_frames=256", "seed=1", f"logger.run_dir={tmp_path / 'b'}")
    for name in ("losses/loss_critic", "train/episode_return", "eval/episode_return"):
        np.testing.assert_array_equal(
            read_scalar(tmp_path / "again", name), read_scalar(tiny_run, name)
        )
    b, a = (read_scalar(d, "losses/loss_critic") for d in (tmp_path / "b", tiny_run))
    assert not np.array_equal(b, a), "another seed, another curve"


@pytest.mark.slow
def test_load_policy_round_trip(tiny_run):
    policy = load_policy(tiny_run / "last.pt")
    env = load_env(tiny_run / "last.pt")
    try:
        assert env.num_joints == 5 and env.max_episode_steps == 30
        actor, _ = make_models(SnakeConfig(**load_checkpoint(tiny_run / "last.pt")["env_kwargs"]))
        actor.load_state_dict(load_checkpoint(tiny_run / "last.pt")["actor"])
        td = env.reset()
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            expected = actor(td.clone())["action"]
        got = policy(td.clone())["action"]  # deterministic outside any context
        assert torch.equal(got, expected)
        assert torch.equal(policy(td.clone())["action"], got)
        (metrics,) = evaluate(env, policy)
        assert metrics["episode_steps"] <= 30
    finally:
        env.close()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["loss.gama=0.9"], "gama"),
        (["collector.total_frames=0"], "collector.total_frames=0 is out of range"),
        (["collector.total_frames=-5"], "collector.total_frames=-5"),
        (["resume=/nonexistent/last.pt"], "does not exist"),
        (["--lr", "3"], "not accepted"),
        (["env.preset=nope"], "preset 'nope' is not known"),
        (["loss.epochs=0"], "loss.epochs=0 is out of range"),
        (["collector.frames_per_batch=2001"], "does not split evenly over env.num_workers=2 x"),
        (["seed=-1"], "seed=-1 is out of range; accepted: an integer in [0, 4294967295]"),
    ],
)
def test_recipe_bad_config_is_one_line_error(args, message):
    proc = run_in_process("ppo_snake.py", *args)
    assert proc.returncode == 2
    assert message in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_the_recipe_s_process_answers_bad_config_with_one_line_and_exit_2():
    proc = run_recipe("loss.gama=0.9", check=False)
    assert proc.returncode == 2
    assert "gama" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_resume_with_another_joint_count_is_one_line_error(tiny_run):
    proc = run_recipe(
        f"resume={tiny_run / 'last.pt'}",
        "env.overrides.num_joints=6",
        "collector.total_frames=512",
        check=False,
    )
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "continues its run in place" in proc.stderr
    assert "env.overrides.num_joints=5 -> 6" in proc.stderr
    branch = tiny_run.parent / "branch"  # a branch may change settings, not the networks' shapes
    proc = run_recipe(
        f"resume={tiny_run / 'last.pt'}",
        "env.overrides.num_joints=6",
        f"logger.run_dir={branch}",
        check=False,
    )
    assert proc.returncode == 2
    assert "trained with num_joints=5; the env now has num_joints=6" in proc.stderr


def test_corrupt_checkpoint_is_one_line_error(tmp_path):
    bad = tmp_path / "last.pt"
    bad.write_bytes(b"not a checkpoint")
    proc = run_in_process("ppo_snake.py", f"resume={bad}")
    assert proc.returncode == 2 and "not readable" in proc.stderr


class ConstantRewardEnv(EnvBase):
    """Reward 1 every step, never terminates, truncated every `horizon` steps."""

    def __init__(self, horizon=20, truncation_is_termination=False):
        super().__init__(batch_size=torch.Size([]))
        self.horizon, self.as_termination = horizon, truncation_is_termination
        self.observation_spec = Composite(observation=Unbounded(shape=(1,)))
        self.action_spec = Unbounded(shape=(1,))
        self.reward_spec = Unbounded(shape=(1,))
        self.done_spec = Composite(
            done=Categorical(2, shape=(1,), dtype=torch.bool),
            terminated=Categorical(2, shape=(1,), dtype=torch.bool),
            truncated=Categorical(2, shape=(1,), dtype=torch.bool),
        )

    def _reset(self, td=None, **kwargs):
        self.t = 0
        return TensorDict({"observation": torch.ones(1), **self._flags(False)}, [])

    def _step(self, td):
        self.t += 1
        cut = self.t >= self.horizon
        flags = self._flags(cut)
        return TensorDict({"observation": torch.ones(1), "reward": torch.ones(1), **flags}, [])

    def _flags(self, cut):
        cut = torch.tensor([cut])
        terminated = cut if self.as_termination else torch.zeros(1, dtype=torch.bool)
        return {"done": cut, "terminated": terminated, "truncated": cut & ~terminated}

    def _set_seed(self, seed):
        pass


def fitted_value(truncation_is_termination: bool, gamma=0.95) -> float:
    torch.manual_seed(0)
    env = ConstantRewardEnv(truncation_is_termination=truncation_is_termination)
    data = env.rollout(200, break_when_any_done=False)
    critic = ValueOperator(nn.Linear(1, 1), in_keys=["observation"])
    advantage = GAE(gamma=gamma, lmbda=0.95, value_network=critic, average_gae=False)
    optim = torch.optim.Adam(critic.parameters(), lr=0.5)
    for _ in range(300):
        with torch.no_grad():
            advantage(data)
        loss = (critic(data.clone())["state_value"] - data["value_target"]).pow(2).mean()
        optim.zero_grad()
        loss.backward()
        optim.step()
    return critic(env.reset())["state_value"].item()


def test_gae_bootstraps_through_time_limits():
    # SB3's test_gae: the env never terminates, so V = 1 / (1 - gamma) = 20 everywhere
    assert fitted_value(truncation_is_termination=False) == pytest.approx(20.0, rel=0.05)
    # had the time limit been treated as a failure, the value would fall well short
    assert fitted_value(truncation_is_termination=True) < 17.0


@pytest.mark.parametrize("entropy, lagged", [(False, False), (True, False), (False, True)])
def test_a_minibatch_of_the_loss_s_keys_gives_the_loss_and_gradients_of_the_whole_batch(
    entropy, lagged
):
    from torchrl.objectives import ClipPPOLoss

    from snake_trl.train.collection import ppo_minibatch_keys

    torch.manual_seed(0)
    env = SnakeEnv(num_joints=5, seed=0)
    actor, critic = make_models(env.config)
    with torch.no_grad():
        data = env.rollout(20, actor)
        GAE(gamma=0.95, lmbda=0.95, value_network=critic)(data)
    loss = ClipPPOLoss(
        actor, critic, entropy_bonus=entropy, normalize_advantage=True, delay_actor=lagged
    )
    keys = ppo_minibatch_keys(loss)
    assert len(keys) < len(list(data.keys(True, True))) / 4, "most of the batch is left out"
    results = []
    for batch in (data, data.select(*keys, strict=False)):
        loss.zero_grad()
        torch.manual_seed(1)  # the entropy is estimated from samples
        out = loss(batch.clone())
        total = out["loss_objective"] + out["loss_critic"] + out.get("loss_entropy", 0.0)
        total.backward()
        grads = [p.grad.clone() for p in loss.parameters() if p.grad is not None]
        results.append([out["loss_objective"], out["loss_critic"], *grads])
    for whole, selected in zip(*results, strict=True):
        assert torch.equal(whole, selected)


@pytest.mark.slow
def test_evaluate_recipe_compares_with_the_serpenoid(tiny_run, tmp_path):
    run_script(
        "evaluate.py",
        str(tiny_run / "last.pt"),
        "--out",
        str(tmp_path),
        "--episodes",
        "2",
        "--reset-noise",
        "0.05",
    )
    result = json.loads((tmp_path / "comparison.json").read_text())
    for gait in ("PPO", "serpenoid"):
        assert len(result[gait]["episodes"]) == 2
        assert "mean_abs_power_w" in result[gait]["summary"]
        assert (tmp_path / f"{gait.lower()}.gif").stat().st_size > 1000
    assert result["PPO"]["paper"]["time_to_target_s"] == 28.2, "the label finds the paper's row"
    noisy = [e["episode_return"] for e in result["serpenoid"]["episodes"]]
    assert noisy[0] != noisy[1], "with reset noise the two episodes start differently"
    # episode k starts where SnakeEnv(seed=k) does, as every scored gait's start k
    from snake_trl import SnakeConfig
    from snake_trl.sim.serpenoid import play_gait
    from snake_trl.train.checkpoints import load_checkpoint

    env = load_checkpoint(tiny_run / "last.pt")["env_kwargs"]
    second = play_gait(SnakeConfig(**{**env, "reset_noise": 0.05}), seed=1)
    assert noisy[1] == pytest.approx(second["episode_return"])
    assert (tmp_path / "trajectories.png").stat().st_size > 1000
    assert (tmp_path / "shape.png").stat().st_size > 1000, "amplitude and lag along the body"
    # a learned gait labelled like the equation gait keeps its own entry
    import torch

    ckpt = load_checkpoint(tiny_run / "last.pt")
    torch.save({**ckpt, "label": "serpenoid"}, tmp_path / "named.pt")
    from conftest import run_in_process

    out = tmp_path / "named"
    args = (str(tmp_path / "named.pt"), "--out", str(out), "--episodes", "1", "--video", "none")
    assert run_in_process("evaluate.py", *args).returncode == 0
    result = json.loads((out / "comparison.json").read_text())
    assert {"serpenoid (learned)", "serpenoid"} <= set(result)


@pytest.mark.slow
def test_evaluate_writes_an_mp4_of_each_gait(tiny_run, tmp_path):
    import imageio.v2 as imageio
    from snake_trl.recipes import evaluate

    evaluate.main([str(tiny_run / "last.pt"), "--out", str(tmp_path), "--video", "mp4"])
    for gait in ("ppo", "serpenoid"):
        reader = imageio.get_reader(tmp_path / f"{gait}.mp4", format="FFMPEG")
        assert reader.count_frames() >= 4, "one frame every 6 steps of a 30-step episode"
    assert not list(tmp_path.glob("*.gif")) and not list(tmp_path.glob(".*.tmp*"))


@pytest.mark.slow
def test_evaluate_logs_each_video_to_the_runs_own_logger(tiny_run, tmp_path):
    from snake_trl.recipes import evaluate
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    ckpt = load_checkpoint(tiny_run / "last.pt")
    assert "scalars" not in ckpt["logger"].get("local", {}), "the CSV files hold the scalars"
    evaluate.main([str(tiny_run / "last.pt"), "--out", str(tmp_path / "csv"), "--log-video"])
    for gait in ("ppo", "serpenoid"):  # torchrl's CSV logger: a uint8 (N, T, C, H, W) tensor
        video = torch.load(tiny_run / "logs" / "videos" / "eval" / f"{gait}_256.pt")
        # a frame every 6 steps of its 30-step episode, and its end pose
        assert video.dtype == torch.uint8 and video.shape[:3] == (1, 6, 3), video.shape
    alone = tmp_path / "alone"  # a checkpoint copied without its run: its folder stays as it is
    alone.mkdir()
    shutil.copy(tiny_run / "last.pt", alone)
    evaluate.main([str(alone / "last.pt"), "--out", str(tmp_path / "alone_out"), "--log-video"])
    assert [p.name for p in alone.iterdir()] == ["last.pt"]
    assert (tmp_path / "alone_out" / "logs" / "videos" / "eval" / "ppo_256.pt").is_file()
    tb = tmp_path / "tb"
    run_recipe(
        *TINY, "collector.total_frames=128", "logger.backend=tensorboard", f"logger.run_dir={tb}"
    )
    evaluate.main([str(tb / "last.pt"), "--out", str(tmp_path / "tb_out"), "--log-video"])
    images = {}
    for events in (tb / "logs").glob("events.out.tfevents.*"):
        acc = EventAccumulator(str(events), size_guidance={"images": 0})
        acc.Reload()
        images.update({tag: acc.Images(tag) for tag in acc.Tags()["images"]})
    assert sorted(images) == ["eval/ppo", "eval/serpenoid"]
    assert [e.step for e in images["eval/ppo"]] == [128], "at the checkpoint's frame count"
    assert images["eval/ppo"][0].encoded_image_string[:3] == b"GIF"


def test_a_video_for_a_run_logger_that_cannot_take_one_is_one_line(monkeypatch, tmp_path):
    from snake_trl.recipes import evaluate

    from snake_trl.errors import ConfigError

    es = ROOT / "artifacts" / "energy_saving" / "best" / "last.pt"  # an ES run: no logger
    with pytest.raises(ConfigError, match="carries no run logger"):
        evaluate.main([str(es), "--out", str(tmp_path), "--log-video"])
    ckpt = load_checkpoint(es)
    ckpt["config"] = {"logger": {"backend": "tensorboard", "an old field": 1}}
    torch.save(ckpt, tmp_path / "tb.pt")
    for module in ("moviepy", "moviepy.editor"):  # as if it were not installed (or imported)
        monkeypatch.setitem(sys.modules, module, None)
    with pytest.raises(
        ConfigError, match='needs moviepy.editor; install it with pip install "snake'
    ):
        evaluate.main([str(tmp_path / "tb.pt"), "--out", str(tmp_path), "--log-video"])
    proc = run_script(
        "evaluate.py",
        str(es),
        "--out",
        str(tmp_path),
        "--log-video",
        "--video",
        "none",
        check=False,
    )
    assert proc.returncode == 2 and "--log-video needs a video" in proc.stderr
    assert not list(tmp_path.glob("*.gif")), "refused before any episode"


def test_mp4_without_the_video_extra_names_the_install(monkeypatch, tmp_path):
    from snake_trl.recipes import evaluate

    from snake_trl.errors import ConfigError

    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # as if it were not installed
    with pytest.raises(ConfigError, match='pip install "snake-trl\\[video\\]"'):
        evaluate.main([str(tmp_path / "last.pt"), "--video", "mp4"])


@pytest.mark.slow
def test_plot_curves(tiny_run, tmp_path):
    out = tmp_path / "reward.png"
    run_script("plot_curves.py", str(tiny_run), "--out", str(out), "--title", "$\\frac{$")
    assert out.stat().st_size > 1000  # a title with a "$" is text, not TeX that fails to parse
    proc = run_script("plot_curves.py", str(tiny_run), str(tiny_run), check=False)
    assert proc.returncode == 2 and "is given twice; accepted: each run once" in proc.stderr
    proc = run_script("plot_curves.py", str(tmp_path), "--out", str(out), check=False)
    assert proc.returncode == 2 and "is not a run directory (it has no config.json)" in proc.stderr
    proc = run_script("plot_curves.py", str(tiny_run), "--metric", "train/nothing", check=False)
    assert proc.returncode == 2 and "has logged no 'train/nothing'" in proc.stderr
    assert "eval/speed_mps" in proc.stderr  # what it has instead


def snapshot(run_dir):
    return {p.relative_to(run_dir): p.read_bytes() for p in run_dir.rglob("*") if p.is_file()}


@pytest.mark.slow
def test_a_new_run_into_a_finished_runs_directory_is_refused(tiny_run):
    before = snapshot(tiny_run)
    proc = run_recipe(*TINY, "seed=1", f"logger.run_dir={tiny_run}", check=False)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "already holds a run" in proc.stderr
    assert snapshot(tiny_run) == before, "not a byte of the finished run changed"


@pytest.mark.slow
def test_resuming_best_pt_branches_into_a_new_directory(tiny_run, tmp_path):
    before = snapshot(tiny_run)
    proc = run_recipe(
        f"resume={tiny_run / 'best.pt'}",
        f"logger.run_root={tmp_path}",
        "collector.total_frames=384",
    )
    assert "branches into a new run directory" in proc.stdout
    (branch,) = tmp_path.iterdir()
    assert json.loads((branch / "eval.json").read_text())["frames"] == 384
    assert snapshot(tiny_run) == before


@pytest.mark.slow
def test_a_budget_off_the_batch_resumes_after_its_last_batch(tmp_path):
    run_dir = tmp_path / "run"
    proc = run_recipe(*TINY, "collector.total_frames=200", f"logger.run_dir={run_dir}")
    assert "total_frames=200 is rounded up to 256" in proc.stderr
    assert json.loads((run_dir / "config.json").read_text())["collector"]["total_frames"] == 256
    finished = json.loads((run_dir / "eval.json").read_text())
    (run_dir / "eval.json").unlink()  # killed during the final evaluation
    run_recipe(f"resume={run_dir / 'last.pt'}")
    assert json.loads((run_dir / "eval.json").read_text()) == finished
    # resumed with its own arguments (as a sweep resumes it), the budget rounds the same way
    again = run_recipe(f"resume={run_dir / 'last.pt'}", *TINY, "collector.total_frames=200")
    assert "is finished at its budget, 256 frames" in again.stdout
    # training on past a finished run keeps its evaluation under its frame count
    run_recipe(f"resume={run_dir / 'last.pt'}", "collector.total_frames=384")
    assert json.loads((run_dir / "eval_256.json").read_text()) == finished
    assert json.loads((run_dir / "eval.json").read_text())["frames"] == 384


@pytest.mark.slow
def test_help_lists_the_config(tmp_path):
    proc = run_recipe("--help")
    assert proc.returncode == 0 and proc.stdout.startswith("PPO learns the paper's snake gait")
    assert "loss.clip_epsilon=0.2\n      PPO clip range (Table II)." in proc.stdout


@pytest.mark.slow
def test_the_speed_constrained_objective_trains_logs_and_resumes_its_multiplier(tiny_run, tmp_path):
    run_dir = tmp_path / "run"
    args = ["objective.name=speed_constrained", "objective.target_speed=0.3"]
    run_recipe(*TINY, *args, "collector.total_frames=256", f"logger.run_dir={run_dir}")
    multipliers = read_scalar(run_dir, "losses/multiplier")
    assert [s for s, _ in multipliers] == [128, 256] and all(m >= 0 for _, m in multipliers)
    speeds = read_scalar(run_dir, "losses/batch_speed_mps")
    expected = max(0.0, multipliers[0][1] + 0.5 * (0.3 - speeds[1][1]) / 0.3)
    ckpt = load_checkpoint(run_dir / "last.pt")
    assert float(ckpt["state"]["objective"]["multiplier"]) == pytest.approx(expected, rel=1e-6)
    run_recipe(f"resume={run_dir / 'last.pt'}", "collector.total_frames=384")
    assert [s for s, _ in read_scalar(run_dir, "losses/multiplier")] == [128, 256, 384]
    # a paper-reward run is not continued in place under another objective...
    proc = run_recipe(f"resume={tiny_run / 'last.pt'}", *args, check=False)
    assert proc.returncode == 2 and "objective.name='paper' -> 'speed_constrained'" in proc.stderr
    # ...and a branch from it cannot silently start a multiplier from scratch
    branch = f"logger.run_dir={tmp_path / 'branch'}"
    proc = run_recipe(f"resume={tiny_run / 'last.pt'}", *args, branch, check=False)
    assert proc.returncode == 2 and "holds no objective state" in proc.stderr


class _Recorder:
    """A stand-in collector: each batch is a rollout of the weights last sent to it."""

    def __init__(self, actor, batches: int):
        from snake_trl import SnakeEnv

        self.actor, self.batches, self.sent, self.used = actor, batches, [], []
        self._weight_sync_schemes = {"policy": SimpleNamespace(atomic=True)}  # private copies
        self.env = SnakeEnv(num_joints=5, num_envs=2, seed=0)
        self.policy = make_models(self.env.config)[0]

    def update_policy_weights_(self, weights=None):
        weights = TensorDict.from_module(self.actor) if weights is None else weights
        self.sent.append(weights.clone())
        weights.to_module(self.policy)

    def __iter__(self):
        for _ in range(self.batches):
            self.used.append(TensorDict.from_module(self.policy).clone())
            yield self.env.rollout(4, self.policy)


@pytest.mark.parametrize("lag", [0, 1])
def test_a_lag_of_one_collects_each_batch_with_the_weights_from_before_the_last_update(lag):
    from snake_trl.train.collection import Batches

    actor = make_models(SnakeConfig(num_joints=5))[0]
    collector = _Recorder(actor, batches=4)
    collector.update_policy_weights_()  # what the collector's workers start from
    batches, after = Batches(collector, actor, policy_lag=lag), []
    for _ in batches:
        with torch.no_grad():  # "the update"
            for p in actor.parameters():
                p.add_(1.0)
        after.append(TensorDict.from_module(actor).clone())
    batches.close()
    # batch k is collected by the weights after update k - 1 - lag (the start before any)
    for k, used in enumerate(collector.used):
        expected = after[k - 1 - lag] if k - 1 - lag >= 0 else collector.sent[0]
        assert (used == expected).all(), k
    with pytest.raises(ValueError, match="policy_lag=2; accepted: 0 or 1"):
        Batches(collector, actor, policy_lag=2)
    collector._weight_sync_schemes = None  # workers reading the trainer's weights in place
    with pytest.raises(ValueError, match="policy_lag=1 needs a multi-process collector"):
        Batches(collector, actor, policy_lag=1)


def test_a_lagged_trpo_step_takes_its_ratio_against_the_batch_s_own_log_probs():
    from snake_trl.sim.env import SnakeEnv
    from snake_trl.train.trpo import TRPOStep

    torch.manual_seed(0)
    env = SnakeEnv(num_joints=5, num_envs=4, seed=0)
    actor = make_models(env.config)[0]
    with torch.no_grad():
        batch = env.rollout(8, actor).reshape(-1)
    batch["advantage"] = torch.randn(batch.shape + (1,))
    start = {k: v.clone() for k, v in actor.state_dict().items()}

    def step(behaviour_ratio, log_prob=None):
        actor.load_state_dict(start)
        data = batch.clone()
        if log_prob is not None:
            data["action_log_prob"] = log_prob
        return TRPOStep(actor, behaviour_ratio=behaviour_ratio).step(data)["expected_improvement"]

    # collected by the actor itself, the batch's log-probs are the actor's: the same step
    assert step(True) == pytest.approx(step(False), rel=1e-4)
    # collected by another policy, the ratio pi / pi_behaviour weights the surrogate
    assert step(True, batch["action_log_prob"] + 0.5 * torch.randn(batch.shape)) != pytest.approx(
        step(False), rel=1e-2
    )


@pytest.mark.parametrize(
    ("script", "compiled", "epochs"),
    [
        ("ppo_snake.py", "step", "loss.epochs=2"),
        ("trpo_snake.py", "critic_step", "loss.value_epochs=2"),
    ],
)
def test_optim_compile_compiles_the_minibatch_step_that_every_minibatch_runs(
    script, compiled, epochs, monkeypatch, tmp_path
):
    calls = {}

    def fake_compile(fn):
        calls[fn.__name__] = 0

        def counted(*args):
            calls[fn.__name__] += 1
            return fn(*args)

        return counted

    monkeypatch.setattr(torch, "compile", fake_compile)
    tiny = [a for a in TINY if not a.startswith("loss.epochs")]
    args = [*tiny, epochs, "collector.total_frames=128"]
    for compiles in ("false", "true"):
        run = f"logger.run_dir={tmp_path / compiles}"
        proc = run_in_process(script, *args, f"optim.compile={compiles}", run)
        assert proc.returncode == 0, proc.stderr[-2000:]
    # one batch of 128 frames in minibatches of 64, two epochs: 4 steps, all compiled
    assert calls == {compiled: 4}


def test_the_policy_lag_study_compares_seeds_and_refuses_too_few_runs(tmp_path):
    import importlib.util

    spec = importlib.util.spec_from_file_location("_lag", ROOT / "experiments" / "policy_lag.py")
    lag = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(lag)
    keys = lag.METRICS

    def arm(values):
        return [{k: v for k in keys} for v in values]

    # the lagged mean 10.5 lies within 10 +- 1 (std of 9, 10, 11); 13 does not
    near = lag.compare({"lag0": arm([9, 10, 11]), "lag1": arm([10, 10.5, 11])})
    far = lag.compare({"lag0": arm([9, 10, 11]), "lag1": arm([12.5, 13, 13.5])})
    assert near["speed_mps"]["within_spread"] and not far["speed_mps"]["within_spread"]
    assert far["speed_mps"]["difference"]["diff"] == pytest.approx(3.0)
    assert far["speed_mps"]["difference"]["low"] > 0
    text = lag.readme(
        {
            "algorithm": "TRPO",
            "starts": 20,
            "runs": {"lag0": [1] * 3, "lag1": [1] * 3},
            "metrics": far,
        },
        "x",
    )
    assert text.startswith("# Policy lag: TRPO collecting during its update")
    assert "| speed (m/s) | 10.000 [7.516, 12.484] | 13.000 [" in text and "| False |" in text
    (tmp_path / "lag0").mkdir()
    proc = run_in_process("experiments/policy_lag.py", "--out", str(tmp_path))
    assert proc.returncode == 2
    assert "finished runs lag0: 0, lag1: 0; accepted: at least 2 of each lag" in proc.stderr


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "value"), [("adam", "notastate"), ("sampler", {}), ("rng", "short")]
)
def test_a_resume_from_a_checkpoint_whose_state_does_not_fit_is_one_line(tiny_run, name, value):
    ckpt = load_checkpoint(tiny_run / "last.pt")
    if name == "rng":
        ckpt["rng"] = torch.zeros(10, dtype=torch.uint8)
    else:
        ckpt["state"][name] = value
    bad = tiny_run.parent / f"bad_{name}.pt"
    torch.save(ckpt, bad)
    branch = tiny_run.parent / f"branch_{name}"
    proc = run_recipe(
        f"resume={bad}", f"logger.run_dir={branch}", "collector.total_frames=512", check=False
    )
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert (
        f"state.{name} does not fit" if name != "rng" else "out of range or unknown: rng"
    ) in proc.stderr
    assert not branch.exists(), "nothing is written before the checkpoint is known to fit"


@pytest.mark.parametrize(
    "edit",
    [
        "sample_list_text",
        "sample_list_outside",
        "sample_list_floats",
        "lr_text",
        "moment_shape",
        "step_negative",
        "moment_nan",
        "square_negative",
    ],
)
def test_a_training_state_that_loads_but_cannot_train_is_refused(edit):
    """load_state_dict takes an optimizer's or a sampler's contents as they are; `check_state`
    refuses what would fail mid-update (then one line naming the state, before any write)."""
    from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement

    from snake_trl.train.checkpoints import check_state

    net = torch.nn.Linear(3, 3)
    adam = torch.optim.Adam(net.parameters(), lr=1e-3)
    net(torch.ones(1, 3)).sum().backward()
    adam.step()
    sampler = SamplerWithoutReplacement()
    sampler.load_state_dict(
        {
            "len_storage": 128,
            "_sample_list": torch.randperm(128),
            "drop_last": False,
            "_ran_out": False,
        }
    )
    check_state(adam), check_state(sampler)  # as saved: both fit
    state = sampler.state_dict()
    if edit.startswith("sample_list"):
        state["_sample_list"] = {
            "sample_list_text": "abc",
            "sample_list_outside": torch.arange(128) + 1000,
            "sample_list_floats": torch.rand(128),
        }[edit]
        sampler.load_state_dict(state)
        obj = sampler
    else:
        saved = adam.state_dict()
        if edit == "lr_text":
            saved["param_groups"][0]["lr"] = "x"
        elif edit == "step_negative":  # torch's update would take a complex root
            saved["state"][0]["step"] = torch.tensor(-5.0)
        elif edit == "moment_nan":
            saved["state"][0]["exp_avg"] = torch.full((3, 3), float("nan"))
        elif edit == "square_negative":
            saved["state"][0]["exp_avg_sq"] = -torch.ones(3, 3)
        else:
            saved["state"][0]["exp_avg"] = torch.zeros(3, 4)
        adam.load_state_dict(saved)
        obj = adam
    with pytest.raises(ValueError, match="accepted|not a|not finite"):
        check_state(obj)


def test_a_resumed_optimizer_keeps_this_run_s_settings_and_the_checkpoint_s_moments():
    """A branch may change ``optim.lr``: the optimizer a run builds keeps its own learning rate
    and hyperparameters (a checkpoint's hand-edited betas or eps do not reach it either), and
    takes the checkpoint's moments and step counts."""
    from snake_trl.train.checkpoints import load_state

    net = torch.nn.Linear(3, 3)
    parent = torch.optim.Adam(net.parameters(), lr=2e-4)
    net(torch.ones(1, 3)).sum().backward()
    parent.step()
    saved = parent.state_dict()
    saved["param_groups"][0].update(lr=0.9, betas=(1.5, 0.999), eps=-1.0)
    branch = torch.optim.Adam(net.parameters(), lr=1e-3)
    load_state(branch, saved)
    group = branch.param_groups[0]
    assert group["lr"] == 1e-3 and group["betas"] == (0.9, 0.999) and group["eps"] == 1e-8
    moments = branch.state[group["params"][0]]
    assert torch.equal(moments["exp_avg"], saved["state"][0]["exp_avg"])
    assert moments["step"] == 1


def test_evaluation_episodes_with_no_evaluation_before_the_final_one_are_said_unused(tmp_path):
    from conftest import merged

    args = merged(*TINY, "eval.interval_frames=100000", "eval.episodes=3")
    out = run_recipe(*args, "collector.total_frames=128", f"logger.run_dir={tmp_path / 'r'}")
    assert "note: eval.episodes=3 is not used: eval.interval_frames=100000" in out.stdout


def test_a_branch_at_its_checkpoint_s_own_frames_is_refused(tmp_path):
    run_recipe(*TINY, "collector.total_frames=128", f"logger.run_dir={tmp_path / 'run'}")
    branch = tmp_path / "branch"
    proc = run_recipe(
        f"resume={tmp_path / 'run' / 'last.pt'}",
        "collector.total_frames=128",
        f"logger.run_dir={branch}",
        check=False,
    )
    assert proc.returncode == 2 and "a branch would train nothing" in proc.stderr, proc.stderr
    assert not branch.exists(), "a refused branch makes no directory"
