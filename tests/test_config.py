"""The recipes' config system, called in-process: every numeric field's range and finiteness,
the budget rounding, and --help."""

import importlib.util
import math
import re
import sys

import pytest
from conftest import ROOT

from snake_trl.errors import ConfigError
from snake_trl.train.help import config_help
from snake_trl.train.parsing import parse_config, to_dict


def recipe(name):
    spec = importlib.util.spec_from_file_location(f"_test_{name}", ROOT / "recipes" / f"{name}.py")
    module = sys.modules[spec.name] = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.Config


PPO, TRPO = recipe("ppo_snake"), recipe("trpo_snake")


@pytest.mark.parametrize(
    ("schema", "arg", "message"),
    [
        (
            PPO,
            "loss.gamma=1.5",
            "loss.gamma=1.5 is out of range; accepted: a finite number in (0, 1]",
        ),
        (PPO, "loss.gamma=nan", "loss.gamma=nan is out of range"),
        (PPO, "loss.gamma=0", "loss.gamma=0.0 is out of range"),
        (PPO, "loss.gae_lambda=1.01", "loss.gae_lambda=1.01 is out of range"),
        (
            PPO,
            "loss.clip_epsilon=50",
            "loss.clip_epsilon=50.0 is out of range; accepted: a finite number in (0, 1)",
        ),
        (PPO, "loss.critic_coeff=inf", "loss.critic_coeff=inf"),
        (PPO, "loss.entropy_coeff=-1", "loss.entropy_coeff=-1.0"),
        (PPO, "loss.epochs=0", "loss.epochs=0 is out of range; accepted: an integer in [1, 1000]"),
        (PPO, "loss.mini_batch_size=4000", "loss.mini_batch_size=4000 is out of range"),
        (PPO, "optim.lr=inf", "optim.lr=inf is out of range; accepted: a finite number in (0, 1]"),
        (PPO, "optim.lr=-0.1", "optim.lr=-0.1"),
        (PPO, "optim.max_grad_norm=nan", "optim.max_grad_norm=nan"),
        (PPO, "seed=99999999999999999999", "seed=99999999999999999999 is out of range"),
        (PPO, "seed=abc", "Value 'abc' of type 'str' could not be converted to Integer"),
        (PPO, "env.num_workers=0", "env.num_workers=0 is out of range"),
        (PPO, "env.num_workers=abc", "could not be converted to Integer"),
        (PPO, "eval.episodes=0", "eval.episodes=0"),
        (PPO, "collector.frames_per_batch=-1", "collector.frames_per_batch=-1"),
        (PPO, "collector.policy_lag=2", "collector.policy_lag=2 is out of range; accepted: an "),
        (
            TRPO,
            ["collector.policy_lag=1", "env.num_workers=1"],
            "collector.policy_lag=1 needs collector worker processes to collect during the "
            "update; env.num_workers=1, accepted: >= 2",
        ),
        (PPO, "logger.backend=nope", "logger.backend='nope' is not known"),
        (TRPO, "loss.gamma=1.5", "loss.gamma=1.5 is out of range"),
        (
            TRPO,
            "loss.backtrack=2",
            "loss.backtrack=2.0 is out of range; accepted: a finite number in (0, 1)",
        ),
        (TRPO, "loss.max_kl=inf", "loss.max_kl=inf"),
        (TRPO, "loss.damping=nan", "loss.damping=nan"),
        (TRPO, "loss.cg_iters=0", "loss.cg_iters=0"),
        (TRPO, "optim.lr=nan", "optim.lr=nan"),
        (
            PPO,
            "logger.run_dir=",
            "logger.run_dir='' is not accepted; accepted: a value (null where",
        ),
        (PPO, "resume=", "resume='' is not accepted"),
        (PPO, "eval.final_episodes=1000000000", "eval.final_episodes=1000000000 is out of range"),
        (PPO, "model.zero_init=5", "model.zero_init='5' is not accepted; accepted: true or false"),
        (TRPO, "logger.progress_bar=2", "logger.progress_bar='2' is not accepted; accepted: true"),
    ],
)
def test_every_numeric_field_has_its_range(schema, arg, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        parse_config(schema, arg if isinstance(arg, list) else [arg])


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("anisotropic_friction=[nan,0.01,0.01]", "anisotropic_friction=['nan', 0.01, 0.01] is not"),
        ("anisotropic_friction=[-1,-1,-1]", "anisotropic_friction=[-1, -1, -1] is out of range"),
        ("anisotropic_friction=[1]", "accepted: 3 finite numbers"),
        (
            "include_joint_state=maybe",
            "include_joint_state='maybe' is not accepted; accepted: true",
        ),
        ("render_size=[-5,10]", "render_size=[-5, 10] is out of range"),
        ("render_size=[0,0]", "render_size=[0, 0] is out of range"),
        ("motor_force=inf", "motor_force='inf' is out of range"),
        ("motor_force=.inf", "motor_force=inf is out of range"),
        ("goal_reward=.nan", "goal_reward=nan"),
        ("num_joints=70", "num_joints=70 is out of range"),
    ],
)
def test_env_overrides_are_checked_with_the_env_messages(override, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        parse_config(PPO, [f"env.overrides.{override}"])


@pytest.mark.parametrize(
    "overrides, said",
    [
        ("reset_noise: -1", "env.overrides.reset_noise=-1 is out of range"),
        ("bogus: 2", "env.overrides.bogus=2 is not a SnakeConfig field"),
    ],
)
def test_a_bad_env_override_in_a_config_file_names_the_file(tmp_path, overrides, said):
    path = tmp_path / "run.yaml"
    path.write_text(f"env:\n  overrides:\n    {overrides}\n")
    with pytest.raises(ConfigError) as caught:
        parse_config(PPO, [f"config={path}"])
    assert said in str(caught.value) and f"(from config={path})" in str(caught.value)


def test_an_unknown_env_preset_is_named_as_env_preset():
    with pytest.raises(ConfigError, match="env.preset=nope: preset 'nope' is not known"):
        parse_config(PPO, ["env.preset=nope"])


def test_a_missing_logger_package_names_the_install(monkeypatch):
    import importlib.util as util

    real = util.find_spec
    monkeypatch.setattr(
        util, "find_spec", lambda name: None if name == "tensorboard" else real(name)
    )
    with pytest.raises(ConfigError, match="needs the tensorboard package.*pip install tensorboard"):
        parse_config(PPO, ["logger.backend=tensorboard"])


def test_a_budget_off_the_batch_is_rounded_up_and_said():
    cfg = parse_config(PPO, ["collector.total_frames=3000"])
    assert cfg.collector.total_frames == 4000
    assert cfg.collector.note.endswith(
        "total_frames=3000 is rounded up to 4000, 2 whole batches of 2000"
    )
    assert parse_config(PPO, ["collector.total_frames=4000"]).collector.total_frames == 4000


def test_a_config_file_sets_fields_under_the_command_line(tmp_path):
    yaml = tmp_path / "run.yaml"
    yaml.write_text("seed: 3\nloss:\n  gamma: 0.99\ncollector:\n  total_frames: 6000\n")
    cfg = parse_config(PPO, [f"config={yaml}", "loss.gamma=0.97"])
    assert (cfg.seed, cfg.loss.gamma, cfg.collector.total_frames) == (3, 0.97, 6000)

    saved = tmp_path / "config.json"  # a run's own config.json re-runs its settings
    saved.write_text('{"seed": 5, "loss": {"clip_epsilon": 0.1}}')
    assert parse_config(PPO, [f"config={saved}"]).loss.clip_epsilon == 0.1

    (tmp_path / "bad.yaml").write_text("loss:\n  gamma: 2.0\n")
    with pytest.raises(ConfigError, match=r"loss.gamma=2.0 is out of range.*\(from config="):
        parse_config(PPO, [f"config={tmp_path / 'bad.yaml'}"])
    with pytest.raises(ConfigError, match=r"out of range.*\(from the checkpoint's saved config\)$"):
        parse_config(PPO, [], base={"loss": {"gamma": 5.0}})  # a resumed run's edited value
    with pytest.raises(ConfigError, match=r"out of range; accepted: [^;]*1\]$"):  # typed: no source
        parse_config(PPO, ["loss.gamma=3"], base={"loss": {"gamma": 5.0}})
    (tmp_path / "typo.yaml").write_text("loss:\n  gama: 0.9\n")
    with pytest.raises(ConfigError, match="gama"):
        parse_config(PPO, [f"config={tmp_path / 'typo.yaml'}"])
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="is not a mapping"):
        parse_config(PPO, [f"config={tmp_path / 'list.yaml'}"])
    (tmp_path / "torn.yaml").write_text("loss: {gamma: [")
    with pytest.raises(ConfigError, match="is not readable as YAML or JSON"):
        parse_config(PPO, [f"config={tmp_path / 'torn.yaml'}"])
    with pytest.raises(ConfigError, match="config='nowhere.yaml' does not exist"):
        parse_config(PPO, ["config=nowhere.yaml"])


@pytest.mark.parametrize(
    "path",
    [
        "runs/a #1",
        "runs/two\nlines",
        "runs/\udcff",
        "runs/{x}: [y]",
        "runs/${x}_${env:H}",
        "a\\${x}",
    ],
)
def test_a_path_from_the_command_line_is_taken_literally(path):
    """A text value is never YAML nor an OmegaConf interpolation: `#` starts no comment, a
    newline or a byte that is not UTF-8 is kept, ``${x}`` is text, so a run writes into
    exactly the directory named, and its saved config reads back as the same."""
    cfg = parse_config(PPO, [f"logger.run_dir={path}", f"resume={path}/last.pt"])
    assert cfg.logger.run_dir == path and cfg.resume == f"{path}/last.pt"
    with pytest.raises(ConfigError, match=re.escape(f"preset {path!r} is not known")):
        parse_config(PPO, [f"env.preset={path}"])  # read as it was given
    saved = to_dict(cfg)
    assert saved["logger"]["run_dir"] == path
    assert parse_config(PPO, [], base=saved).logger.run_dir == path


def test_the_missing_value_marker_is_refused_as_text():
    with pytest.raises(ConfigError, match="logger.run_dir='\\?\\?\\?' is not accepted"):
        parse_config(PPO, ["logger.run_dir=???"])


def test_null_and_numbers_keep_their_meaning_beside_literal_text():
    cfg = parse_config(PPO, ["logger.run_dir=null", "seed=3", "env.overrides.reset_noise=0.05"])
    assert cfg.logger.run_dir is None and cfg.seed == 3
    assert dict(cfg.env.overrides) == {"reset_noise": 0.05}
    with pytest.raises(ConfigError, match="run_dirr"):
        parse_config(PPO, ["logger.run_dirr=x"])


@pytest.mark.parametrize(
    ("arg", "read"),
    [
        ("seed=010", "8"),  # octal
        ("seed=1:00", "60"),  # base 60
        ("seed=1_0", "10"),
        ("env.overrides.reset_noise=0x10", "16"),
        ("env.overrides.include_joint_state=yes", "True"),
        ("env.overrides.include_joint_state=off", "False"),
    ],
)
def test_a_yaml_1_1_spelling_of_a_number_or_a_switch_is_refused(tmp_path, arg, read):
    """What the config's YAML 1.1 parser reads is not what the text says to a reader."""
    key, value = arg.split("=")
    message = f"'{value}' is not accepted: YAML 1.1 reads it as {read}; accepted: a decimal"
    with pytest.raises(ConfigError, match=f"^{re.escape(key)}={message}"):
        parse_config(PPO, [arg])
    text = value
    for part in reversed(key.split(".")):  # {env: {overrides: {reset_noise: 0x10}}}
        text = f"{{{part}: {text}}}"
    (tmp_path / "c.yaml").write_text(text + "\n")
    with pytest.raises(ConfigError, match=f"^config='.*c.yaml': {message}"):
        parse_config(PPO, [f"config={tmp_path / 'c.yaml'}"])
    cfg = parse_config(PPO, ["seed=10", "loss.gamma=1e-3", "env.overrides.reset_noise=.05"])
    assert (cfg.seed, cfg.loss.gamma, cfg.env.overrides["reset_noise"]) == (10, 1e-3, 0.05)


def test_help_lists_every_group_with_defaults_and_docs():
    text = config_help(PPO, "PPO learns the gait.")
    assert text.startswith("PPO learns the gait.")
    assert "loss.gamma=0.95\n      Discount factor (Table II)" in text
    assert "collector.total_frames=100000" in text and "optim.lr=0.0002" in text
    for group in ("env:", "collector:", "optim:", "logger:", "eval:", "loss:"):
        assert f"\n{group}\n" in text, group
    assert "seed=0\n      Seeds torch" in text
    assert "The critic's Adam" not in text  # a group's own docstring is not a field's
    assert "loss.max_kl=0.01\n      The trust region" in config_help(TRPO)


@pytest.mark.slow
def test_the_omega_sweep_refuses_low_above_high():
    from conftest import run_script

    proc = run_script("experiments/serpenoid.py", "--omega-sweep", "2.0", "1.0", "0.1", check=False)
    assert proc.returncode == 2 and "accepted: finite LOW <= HIGH and STEP > 0" in proc.stderr


class FakeLogger:
    def __init__(self, calls, kind, **kwargs):
        self.calls = calls
        calls.append((kind, kwargs))

    def log_hparams(self, hparams):
        self.calls.append(("hparams", hparams))

    def load_state_dict(self, state):
        self.calls.append(("state", state))


def test_the_loggers_carry_the_run_name_project_and_config(monkeypatch, tmp_path):
    import snake_trl.train.run as runs

    calls = []
    monkeypatch.setattr(runs, "get_logger", lambda kind, **kw: FakeLogger(calls, kind, **kw))
    cfg = PPO()
    run = tmp_path / "ppo_snake__paper__0__x"
    cfg.logger.backend = "wandb"  # set after the check that the package is installed
    runs.make_logger(to_dict(cfg), run)
    kind, kwargs = calls.pop()
    assert kind == "wandb" and kwargs["experiment_name"] == run.name
    assert kwargs["wandb_kwargs"]["project"] == "snake_trl"
    assert kwargs["wandb_kwargs"]["config"]["loss"]["gamma"] == cfg.loss.gamma
    assert "id" not in kwargs["wandb_kwargs"], "a new run gets a new W&B run"
    # a resume in place (its checkpoint's logger state) logs on to the same W&B run
    state = {"exp_name": run.name, "local": {"id": "r1"}}
    runs.make_logger(to_dict(cfg), run, state)
    assert calls.pop() == ("state", state), "torchrl restores its own counters"
    kind, kwargs = calls.pop()
    assert kwargs["wandb_kwargs"]["id"] == "r1" and kwargs["wandb_kwargs"]["resume"] == "allow"
    cfg.logger.backend = "tensorboard"
    runs.make_logger(to_dict(cfg), run)
    (kind, hparams), (tb, kwargs) = calls.pop(), calls.pop()
    assert tb == "tensorboard" and kwargs["experiment_name"] == "logs"
    assert kind == "hparams" and hparams["loss.gamma"] == cfg.loss.gamma
    assert hparams["env.preset"] == "paper" and hparams["seed"] == 0


def tensorboard_run(path, metric="train/episode_return", value=None):
    """A run directory whose torchrl TensorBoard logger wrote two values of `metric` (returns
    of -5 and -3, or `value` twice)."""
    from torchrl.record.loggers import get_logger

    path.mkdir()
    (path / "config.json").write_text("{}")
    logger = get_logger("tensorboard", logger_name=str(path), experiment_name="logs")
    for step, logged in ((100, -5.0), (200, -3.0)):
        logger.log_scalar(metric, logged if value is None else value, step=step)
    logger.experiment.close()
    return path


def test_tensorboard_logs_are_read_and_plotted_like_csv(tmp_path):
    from snake_trl.infra.rundir import read_scalar
    from snake_trl.studies.plots import plot_curves

    run = tensorboard_run(tmp_path / "run")
    rows = read_scalar(run, "train/episode_return")
    assert rows.tolist() == [[100, -5.0], [200, -3.0]]
    with pytest.raises(FileNotFoundError, match="no 'train/speed'.*it has: train/episode_return"):
        read_scalar(run, "train/speed")
    plot_curves([run], "train/episode_return", tmp_path / "reward.png", bins=2)
    assert (tmp_path / "reward.png").stat().st_size > 1000
    never = tensorboard_run(tmp_path / "never", "eval/time_to_target_s", math.nan)
    with pytest.raises(ValueError, match="has no finite value in 1 run.*nothing to plot"):
        plot_curves([never], "eval/time_to_target_s", tmp_path / "t.png", bins=2)


def test_tensorboard_logs_without_tensorboard_name_the_install(tmp_path, monkeypatch):
    from snake_trl.infra.rundir import read_scalar

    run = tensorboard_run(tmp_path / "run")
    module = "tensorboard.backend.event_processing.event_accumulator"
    monkeypatch.setitem(sys.modules, module, None)
    with pytest.raises(FileNotFoundError, match='pip install "snake-trl\\[tensorboard\\]"'):
        read_scalar(run, "train/episode_return")


def test_command_line_text_is_literal_under_an_env_override_too(monkeypatch):
    from snake_trl.train.parsing import parse_config

    monkeypatch.setenv("SNAKE_PROBE", "resolved")
    literal = "env.overrides.action_mode='${oc.env:SNAKE_PROBE}' is not known"  # not resolved
    with pytest.raises(ConfigError, match=re.escape(literal)):
        parse_config(PPO, ["env.overrides.action_mode=${oc.env:SNAKE_PROBE}"])
    assert parse_config(PPO, ["model.zero_init=True", "resume=null"]).model.zero_init is True


def test_an_interpolation_is_refused_where_it_is_written_and_blames_that_source(tmp_path):
    """The command line and config= files are literal: ``${...}`` in a number field is refused
    (it used to resolve on the command line, ``${oc.env:LR}`` setting optim.lr), and a file's
    is named as the file's, not a checkpoint's that is not there."""
    with pytest.raises(ConfigError, match=r"optim.lr='\$\{oc.env:HOME\}' is not accepted: the"):
        parse_config(PPO, ["optim.lr=${oc.env:HOME}"])
    with pytest.raises(ConfigError, match="seed='.*' is not accepted: the command line is literal"):
        parse_config(PPO, ["seed=${loss.epochs}"])
    (tmp_path / "c.yaml").write_text("optim:\n  lr: ${loss.gamma}\n")
    with pytest.raises(ConfigError, match=r"\(key: optim.lr\) in config=.*c.yaml$"):
        parse_config(PPO, [f"config={tmp_path / 'c.yaml'}"])


def test_an_empty_config_file_is_refused_and_an_empty_mapping_is_no_settings(tmp_path):
    empty, none = tmp_path / "empty.yaml", tmp_path / "none.yaml"
    empty.write_text("# the settings were never written\n")
    none.write_text("{}\n")
    with pytest.raises(ConfigError, match=r"empty.yaml' is empty \(no settings"):
        parse_config(PPO, [f"config={empty}"])
    assert parse_config(PPO, [f"config={none}"]) == parse_config(PPO, [])


@pytest.mark.parametrize(
    ("args", "said"),
    [
        (["exploration.beta=0.5"], "exploration.beta=0.5 has no effect without exploration.noise"),
        (["exploration.noise=colored", "exploration.gsde_interval=30"], "gsde_interval=30 has no"),
        (["objective.target_speed=0.4"], "without objective.name=speed_constrained"),
        (["objective.scale=5"], "objective.scale=5.0 has no effect"),
        (["model.feedback_trainable=true"], "model.feedback_trainable=true has no effect"),
        (["seed=1", "seed=2"], r"seed is given 2 times \(seed=1 seed=2\); accepted: once"),
        (["logger.project=mine"], "logger.project='mine' has no effect without logger.backend"),
        (["env.overrides.residual_limit=0.5"], "residual_limit=0.5 has no effect in 'omega' mode"),
        (["env.overrides.wave_slope_range=[-0.1,0.1]"], "has no effect in 'omega' mode"),
    ],
)
def test_a_setting_that_would_be_ignored_is_refused(args, said):
    with pytest.raises(ConfigError, match=said):
        parse_config(PPO, args)

    # the same values where they act are accepted, and a default given anywhere changes nothing
    parse_config(PPO, ["exploration.noise=colored", "exploration.beta=0.5"])
    parse_config(PPO, ["objective.name=speed_constrained", "objective.target_speed=0.4"])
    parse_config(TRPO, ["exploration.beta=1.0"])
    parse_config(PPO, ["env.preset=energy_residual", "env.overrides.residual_limit=0.05"])


def test_an_empty_path_in_a_config_file_is_refused_as_on_the_command_line(tmp_path):
    for tree, key in (
        ("model: {feedback_init: ''}", "model.feedback_init"),
        ("resume: ''", "resume"),
    ):
        path = tmp_path / "c.yaml"
        path.write_text(tree + "\n")
        with pytest.raises(ConfigError, match=rf"{key}='' is not accepted.*\(from config="):
            parse_config(PPO, [f"config={path}"])
