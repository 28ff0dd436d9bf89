"""Bad input to the commands that do not train: one line and exit 2 (or 1 for a file), never
a traceback; Ctrl-C stops a command and its workers at once."""

import json
import re
import signal
import subprocess
import sys
import time
import zipfile

import pytest
from conftest import ROOT, run_in_process


@pytest.mark.parametrize(
    ("script", "args", "message"),
    [
        ("experiments/serpenoid.py", ["--seed", "-1"], "seed=-1 is out of range; accepted:"),
        (
            "experiments/serpenoid.py",
            ["--omega-sweep", "0", "1000", "1e-6"],
            "accepted: at most 10000",
        ),
        ("baselines.py", ["--pick-omegas", "0.1:1000:1e-9"], "accepted: at most 10000"),
        ("baselines.py", ["--joints", "5-1"], "--joints: '5-1' is out of range; accepted:"),
        ("baselines.py", ["--kinds", "hand", "hand"], "repeats a kind; accepted: each kind once"),
        ("baselines.py", ["--pick-omegas", "1:1e300:1e299"], "--pick-omegas: omega=1e+299 is out"),
        ("baselines.py", ["--seed", "3"], "--seed='3' is for --optimize; accepted: --optimize"),
        ("baselines.py", ["--optimize", "--optimized", "nowhere/o.json"], "no folder 'nowhere'"),
        ("plot_curves.py", ["runs/x", "--bins", "-5"], "--bins -5 is out of range; accepted:"),
        ("plot_curves.py", ["runs/x", "--bins", "1000000000"], "accepted: an integer in [1, 1"),
        ("sweep.py", ["--out", "o", "--ray-address", "notaport"], "accepted: auto, host:port"),
        ("sweep.py", ["--out", "o", "--ray-address", "x", "--dry-run"], "accepted: auto, host"),
        ("sweep.py", ["--out", "o", "--ray-address", "h:99999", "--dry-run"], "in [1, 65535]"),
        ("sweep.py", ["--out", "o", "--ray-address", "http://h:1", "--dry-run"], "accepted: auto"),
        (
            "sweep.py",
            ["--out", "o", "--seeds", "0-2,1", "--dry-run"],
            "'0-2,1' repeats 1; accepted",
        ),
        ("frontier.py", ["--joints", "5,5", "--out", "o"], "--joints: '5,5' repeats 5; accepted"),
        ("frontier.py", ["--seed", str(10**20), "--out", "o"], "seed in [0, 2**31)"),
        ("frontier.py", ["--shape", "quadratic", "--out", "o"], "is for --family wave; accepted"),
        ("frontier.py", ["--joints", "", "--out", "o"], "--joints: "),
        ("frontier.py", ["--data", "README.md", "--out", "o"], "is torn or no JSON object"),
        ("frontier.py", ["--data", "nowhere/f.json", "--out", "o"], "no folder 'nowhere' to"),
        ("frontier.py", ["--family", "wave", "--data", "nowhere/f.json"], "no folder 'nowhere'"),
        ("report.py", ["--report", "tests", "--out", "o"], "'tests' is a directory; accepted"),
        ("report.py", ["--matched", "README.md", "--out", "o"], "is torn or no JSON object"),
        ("frontier.py", ["--family", "wave", "--joints", "5", "--out", "o"], "5 has no frontier"),
        ("es_snake.py", ["--preset", "paper", "--out", "o"], "JointFeedback needs a residual env"),
        ("es_snake.py", ["--popsize", "1000000000", "--out", "o"], "accepted: an integer in [2,"),
        ("es_snake.py", ["--generations", "10**9", "--out", "o"], "invalid int value"),
        ("es_snake.py", ["--generations", "1000000000", "--out", "o"], "in [1, 10000]"),
        ("sweep.py", ["--out", "README.md", "--dry-run"], "'README.md' is a file; accepted: a"),
        ("matched_speed.py", ["o", "--out", "o", "--baselines", "nowhere"], "holds no gaits/"),
        ("matched_speed.py", ["tests", "./tests/", "--out", "o"], "'tests' is named twice"),
        ("matched_speed.py", ["o", "--out", "o", "--wave-frontier", "no.json"], "is not a file"),
        ("matched_speed.py", ["tests", "--out", "o", "--best-out", "tests"], "no earlier run copy"),
        ("evaluate.py", ["x.pt", "--out", ""], "argument --out: '' is not accepted; accepted: a"),
        ("evaluate.py", ["x.pt", "--no-gif", "--video", "mp4"], "--video mp4 disagree; accepted"),
        ("replay_check.py", ["x", "--out", "."], "argument --out: '.' is a directory; accepted"),
        # the seventh probe: a flag twice, one for another mode, an output found late
        ("sweep.py", ["--out", "o", "--seeds", "0", "--seeds", "1"], "--seeds is given 2 times;"),
        ("evaluate.py", ["x.pt", "--episodes", "1", "--episodes=2"], "(--episodes --episodes=2)"),
        ("sweep.py", ["--out", "o", "--jobs", "2", "--ray-address", "auto"], "for the local pool"),
        ("frontier.py", ["--out", "o", "--data", "o", "--joints", "5"], "is --out; accepted: a"),
        ("replay_check.py", ["o", "o"], "name one twice; accepted: once each"),
        ("replay_check.py", ["tests", "--out", "/proc/x.json"], "'/proc' cannot be written to"),
        ("report.py", ["--report", "/proc/R.md"], "--report '/proc/R.md': the folder '/proc'"),
        ("report.py", ["--joints-sweep", "nowhere"], "--joints-sweep 'nowhere' is not a direc"),
        ("matched_speed.py", ["tests", "--out", "o", "--best-out", "o"], "--best-out 'o' is --out"),
        (
            "evaluate.py",
            ["x.pt", "--episodes", "2", "--seed", str(2**64 - 1)],
            f"--seed {2**64 - 1} is out of range for --episodes 2; accepted: 0 to 2**64 - 2",
        ),
    ],
)
def test_bad_input_is_one_line_with_exit_2(script, args, message):
    proc = run_in_process(script, *args)
    assert proc.returncode == 2, proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("error:") or ": error:" in last, last  # ours, or argparse's
    assert message in proc.stderr and "Traceback" not in proc.stderr


RUN = "artifacts/deep_rl/scratch_clock/ppo_snake__scratch_clock__s0"


def test_plot_names_a_run_given_twice_a_missing_tex_and_a_failed_write(tmp_path, monkeypatch):
    import shutil

    from snake_trl.studies import plots

    again = f"{RUN}/../{RUN.rsplit('/', 1)[1]}"
    proc = run_in_process("plot_curves.py", RUN, again, "--out", str(tmp_path / "x.png"))
    assert proc.returncode == 2 and f"run {again!r} is given twice" in proc.stderr
    if shutil.which("xelatex") is None:
        proc = run_in_process("plot_curves.py", RUN, "--out", str(tmp_path / "x.pgf"))
        assert proc.returncode == 2 and "needs xelatex, not found; accepted: " in proc.stderr

    def unwritable(fig, path, dpi=110):
        raise FileNotFoundError(2, "No such file or directory", str(path))

    monkeypatch.setattr(plots, "save_figure", unwritable)
    proc = run_in_process("plot_curves.py", RUN, "--out", str(tmp_path / "x.png"))
    assert proc.returncode == 1, proc.stderr  # a write that fails, as every command's
    assert proc.stderr.strip() == f"error: No such file or directory: {tmp_path / 'x.png'}"


def test_baselines_play_only_the_kinds_asked_for(tmp_path, monkeypatch):
    """The pick grid is played for ``pick`` and for ``hand`` (chosen from it), not for others."""
    import contextlib

    episode = {"reached": True, "time_to_target_s": 30.0, "speed_mps": 0.3}
    episode |= {"mean_power_w": 1.0, "mean_abs_power_w": 2.0, "cost_of_transport": 0.1}
    played = []

    class Pool:
        def map(self, fn, jobs):
            played.extend(kind for kind, *_ in jobs)
            return [
                {"kind": k, "num_joints": n, **g, "episodes": [episode] * 2} for k, n, g, *_ in jobs
            ]

    run_in_process("baselines.py", "--jobs", "0")  # loaded, as the command runs it
    fake = lambda jobs: contextlib.nullcontext(Pool())  # noqa: E731
    monkeypatch.setattr(sys.modules["_recipe_baselines"], "process_pool", fake)
    args = ("--kinds", "omega", "--omega-sweep", "1:1.2:0.1", "--out", str(tmp_path))
    assert run_in_process("baselines.py", *args).returncode == 0
    assert played == ["omega"] * 3
    played.clear()
    args = ("--kinds", "hand", "--pick-omegas", "0.5:0.6:0.1", "--out", str(tmp_path))
    assert run_in_process("baselines.py", *args).returncode == 0
    assert played == ["pick", "pick", "hand"]


def test_matched_speed_without_the_hand_tuned_gait_is_refused_before_any_work(tmp_path):
    (tmp_path / "baselines" / "gaits").mkdir(parents=True)  # baselines of 5 joints, say
    args = ("tests", "--out", str(tmp_path / "o"), "--baselines", str(tmp_path / "baselines"))
    proc = run_in_process("matched_speed.py", *args)
    assert proc.returncode == 2 and not (tmp_path / "o").exists(), proc.stderr
    assert "has no 17-joint hand-tuned gait played from 20 starts (it has: none)" in proc.stderr


def test_a_sixth_probe_s_settings_are_refused_where_they_are_read(tmp_path):
    """An output inside a run's directory, a path of spaces, a goal radius that holds the
    target, and a log row of no step."""
    from snake_trl.recipes.ppo_snake import Config

    from snake_trl import SnakeConfig
    from snake_trl.errors import ConfigError
    from snake_trl.infra.rundir import read_scalar
    from snake_trl.train.parsing import parse_config

    run = tmp_path / "run"
    (run / "logs" / "scalars" / "eval").mkdir(parents=True)
    (run / "config.json").write_text("{}")
    for script in ("es_snake.py", "matched_speed.py"):
        args = ["--out", str(run / "inner")] + (["tests"] if script == "matched_speed.py" else [])
        proc = run_in_process(script, *args)
        assert proc.returncode == 2 and "lies inside" in proc.stderr, (script, proc.stderr)
    with pytest.raises(ConfigError, match="logger.run_dir=' ' is not accepted; accepted: a path"):
        parse_config(Config, ["logger.run_dir= "])
    with pytest.raises(ConfigError, match=r"goal_radius=20.0 is out of range; .* \(0.0, 10.0\)"):
        SnakeConfig(goal_radius=20.0)
    (run / "logs" / "scalars" / "eval" / "r.csv").write_text("256,-29.25\n512,-20\nnan,5\n")
    with pytest.warns(UserWarning, match="1 row"):
        assert read_scalar(run, "eval/r").tolist() == [[256.0, -29.25], [512.0, -20.0]]


def test_an_out_that_is_a_file_is_refused_before_any_work(tmp_path):
    (tmp_path / "afile").write_text("")
    proc = run_in_process("experiments/serpenoid.py", "--out", str(tmp_path / "afile"))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines()[-1].endswith("is a file; accepted: a directory")


def test_a_config_value_of_the_wrong_shape_names_its_source(tmp_path):
    from snake_trl.recipes.ppo_snake import Config

    from snake_trl.errors import ConfigError
    from snake_trl.train.parsing import parse_config

    with pytest.raises(ConfigError, match=r"^env.overrides=\[1,2\]: a value of the wrong shape"):
        parse_config(Config, ["seed=1", "env.overrides=[1,2]"])
    (tmp_path / "c.yaml").write_text("env:\n  overrides: [1, 2]\n")
    with pytest.raises(ConfigError, match="c.yaml: a value of the wrong shape"):
        parse_config(Config, [f"config={tmp_path / 'c.yaml'}"])


def test_a_baseline_file_that_does_not_parse_is_left_out_with_a_warning(tmp_path):
    from snake_trl.studies.records import baseline_episodes

    good = {"kind": "hand", "num_joints": 17, "amplitude": 0.2, "omega": 0.48}
    good |= {"phase_offset": 0.4, "starts": 2, "reset_noise": 0.05, "episodes": [{}, {}]}
    (tmp_path / "hand.json").write_text(json.dumps(good))
    (tmp_path / "empty.json").write_text("")
    (tmp_path / "partial.json").write_text('{"kind": "hand"}')
    with pytest.warns(UserWarning, match="empty.json is not a baseline gait") as caught:
        out = baseline_episodes(tmp_path, 2)
    assert list(out) == [("hand", 17)] and len(caught) == 2


def test_malformed_csv_rows_are_left_out_with_a_warning(tmp_path):
    from snake_trl.infra.rundir import read_scalar

    (tmp_path / "logs/scalars/eval").mkdir(parents=True)
    (tmp_path / "logs/scalars/eval/reach_rate.csv").write_text("step,val\n1,0.5\n12,ab\n2,")
    with pytest.warns(UserWarning, match="3 row"):
        rows = read_scalar(tmp_path, "eval/reach_rate")
    assert rows.tolist() == [[1.0, 0.5]]
    (tmp_path / "logs/scalars/eval/reach_rate.csv").write_text("step,val\n1,\n")
    with pytest.warns(UserWarning), pytest.raises(FileNotFoundError, match="holds no"):
        read_scalar(tmp_path, "eval/reach_rate")  # the plot command says it in one line
    (tmp_path / "logs/scalars/eval/reach_rate.csv").write_bytes(b"3,0.25\n\xff\xfe\x00,1\n")
    with pytest.warns(UserWarning, match="1 row"):
        assert read_scalar(tmp_path, "eval/reach_rate").tolist() == [[3.0, 0.25]], "not text"


def test_a_lock_that_is_a_directory_is_named_at_once(tmp_path):
    from snake_trl.errors import LockHeld
    from snake_trl.infra.lock import LOCK, RunLock

    (tmp_path / LOCK).mkdir()
    with pytest.raises(LockHeld, match="is a directory, not a lock"):
        RunLock(tmp_path).acquire()


SLOW_POOL = """
import sys, time

from snake_trl.cli import run_recipe
from snake_trl.infra.pool import process_pool

def work(_):
    time.sleep(600)

def main(argv):
    with process_pool(2) as pool:
        tasks = [pool.submit(work, k) for k in range(2)]
        while len(pool._processes) < 2:
            time.sleep(0.05)
        print("started", *pool._processes, flush=True)
        [t.result() for t in tasks]

if __name__ == "__main__":
    sys.exit(run_recipe(main, []))
"""


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_stops_a_command_and_its_pool_workers_within_seconds(tmp_path, sig):
    script = tmp_path / "slow.py"
    script.write_text(SLOW_POOL)
    proc = subprocess.Popen(
        [sys.executable, str(script)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        # as a shell starts it: an earlier test may have left this process ignoring SIGINT
        # (an env worker's setting, `collection.py`), which a child would inherit
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        started, *workers = proc.stdout.readline().split()
        assert started == b"started" and len(workers) == 2
        time.sleep(1.0)
        proc.send_signal(sig)  # to the main process only, as `kill -INT` or `kill` does
        sent = time.monotonic()
        _, err = proc.communicate(timeout=30)
        assert time.monotonic() - sent < 10
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130 and b"Traceback" not in err and b"interrupted" in err
    deadline = time.monotonic() + 10
    alive = [int(w) for w in workers]
    while alive and time.monotonic() < deadline:
        alive = [w for w in alive if _running(w)]
        time.sleep(0.1)
    assert not alive, f"pool workers {alive} outlived the command"


def test_a_process_started_in_ctrl_c_deferred_begins_with_sigint_blocked():
    from snake_trl.infra.pool import ctrl_c_deferred

    probe = "import signal; print(signal.SIGINT in signal.pthread_sigmask(signal.SIG_BLOCK, []))"
    with ctrl_c_deferred():  # a process exec'd anew, as TorchRL's spawned collector workers are
        child = subprocess.Popen([sys.executable, "-c", probe], stdout=subprocess.PIPE, text=True)
    assert signal.SIGINT not in signal.pthread_sigmask(signal.SIG_BLOCK, []), "ours is restored"
    out, _ = child.communicate(timeout=60)
    assert out.strip() == "True", "a Ctrl-C cannot land in the child's imports"


def _running(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"  # a zombie has ended
    except FileNotFoundError:
        return False


# -- the second probe: each case at its cause ----------------------------------------------
@pytest.mark.parametrize("arg", ["loss.gamma=???", "seed=???", "env.overrides=???"])
def test_the_missing_value_marker_is_refused_for_every_field(arg, tmp_path):
    from snake_trl.recipes.ppo_snake import Config

    from snake_trl.errors import ConfigError
    from snake_trl.train.parsing import parse_config

    with pytest.raises(ConfigError, match=r"='\?\?\?' is not accepted"):
        parse_config(Config, [arg])  # it used to train with the default
    (tmp_path / "c.yaml").write_text('loss:\n  gamma: "???"\n')
    with pytest.raises(ConfigError, match=r"config=.*c\.yaml: loss\.gamma='\?\?\?'"):
        parse_config(Config, [f"config={tmp_path / 'c.yaml'}"])
    (tmp_path / "u.yaml").write_text("a: 1\n")
    with pytest.raises(ConfigError, match=r"Key 'a' not in 'Config'.* in config=.*u\.yaml"):
        parse_config(Config, [f"config={tmp_path / 'u.yaml'}"])


@pytest.mark.parametrize(
    ("field", "value", "named"),
    [
        ("env_kwargs", "paper", "env_kwargs"),
        ("actor", None, "actor"),
        ("config", "notadict", "config"),
        ("frames", -5, "frames"),
        ("frames", float("nan"), "frames"),
        ("rng", "zeros", "rng"),
        ("rng", "short", "rng"),
        ("rng", "badbytes", "rng"),  # the right size, bytes the generator refuses
        ("actor", "sparse", "actor"),
        ("actor", "intkey", "actor"),
        ("actor", "integers", "actor"),  # it loaded, cast, as other weights
        ("config", "textgroup", "config"),
        ("feedback", "notamap", "feedback"),
        ("bogus", None, "env_kwargs.bogus"),
        ("lagged_actor", "notamap", "lagged_actor"),
        ("lagged_actor", "shrunk", "lagged_actor"),  # another network's weights
        ("best_score", float("inf"), "best_score"),  # no evaluation would ever be best again
    ],
)
def test_a_checkpoint_field_of_the_wrong_type_is_one_line(tmp_path, field, value, named):
    import torch

    from snake_trl.errors import ConfigError
    from snake_trl.train.checkpoints import load_checkpoint

    ckpt = load_checkpoint(ROOT / "artifacts/energy_saving/best/last.pt")
    if field == "bogus":
        ckpt["env_kwargs"]["bogus"] = 1
    else:
        special = {"zeros": torch.zeros(3), "short": torch.zeros(10, dtype=torch.uint8)}
        special["badbytes"] = torch.zeros_like(torch.get_rng_state())
        name = next(iter(ckpt["actor"]))
        special["sparse"] = {**ckpt["actor"], name: ckpt["actor"][name].to_sparse()}
        special["intkey"] = {**ckpt["actor"], 5: torch.zeros(1)}
        special["shrunk"] = {**ckpt["actor"], name: ckpt["actor"][name][:1]}
        special["integers"] = {k: t.to(torch.int64) for k, t in ckpt["actor"].items()}
        special["textgroup"] = {"seed": 0, "logger": "x"}
        ckpt[field] = special.get(value, value) if isinstance(value, str) else value
    torch.save(ckpt, tmp_path / "x.pt")
    with pytest.raises(ConfigError, match=rf"out of range or unknown: {named}.*accepted: "):
        load_checkpoint(tmp_path / "x.pt")


@pytest.mark.parametrize(
    ("edit", "said"),
    [
        ("nan", "has weights that are not finite: actor."),
        ("frames", "out of range or unknown: frames"),
        ("joints", "its env_kwargs are not a body this version builds (num_joints=1"),
    ],
)
def test_a_checkpoint_whose_values_cannot_be_is_one_line_naming_it(tmp_path, edit, said):
    import torch

    from snake_trl.errors import ConfigError
    from snake_trl.train.checkpoints import load_checkpoint, load_policy

    ckpt = load_checkpoint(ROOT / "artifacts/deep_rl/residual/best/last.pt")
    if edit == "nan":
        key = next(k for k, v in ckpt["actor"].items() if v.is_floating_point())
        ckpt["actor"][key] = torch.full_like(ckpt["actor"][key], float("nan"))
    elif edit == "frames":
        ckpt["frames"] = 10**13
    else:
        ckpt["env_kwargs"]["num_joints"] = 1
    torch.save(ckpt, tmp_path / "x.pt")
    with pytest.raises(ConfigError, match="x.pt") as caught:
        load_policy(tmp_path / "x.pt")
    assert said in str(caught.value)


def test_evaluate_plays_and_draws_an_episode_of_one_step(tmp_path):
    """The default frame interval fits a short episode, and a gait whose joints had no time to
    move is drawn with amplitude 0 (it used to fail on the fit's missing amplitudes)."""
    import torch

    from snake_trl.train.checkpoints import load_checkpoint

    ckpt = load_checkpoint(ROOT / "artifacts/deep_rl/residual/best/last.pt")
    ckpt["env_kwargs"]["max_episode_steps"] = 1
    torch.save(ckpt, tmp_path / "x.pt")
    proc = run_in_process("evaluate.py", str(tmp_path / "x.pt"), "--episodes", "1")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "shape.png").is_file() and len(list(tmp_path.glob("*.gif"))) == 2


def test_a_checkpoint_without_env_kwargs_is_not_taken_for_another_kind(tmp_path):
    import torch

    from snake_trl.errors import ConfigError
    from snake_trl.train.checkpoints import load_checkpoint

    ckpt = load_checkpoint(ROOT / "artifacts/deep_rl/residual/best/last.pt")
    del ckpt["env_kwargs"]
    torch.save(ckpt, tmp_path / "x.pt")
    with pytest.raises(ConfigError, match="not a snake_trl recipe checkpoint .missing: env_kwargs"):
        load_checkpoint(tmp_path / "x.pt")


def test_a_nan_best_score_and_a_bad_energy_step_are_refused(tmp_path):
    import torch

    from snake_trl import EpisodeEnergy
    from snake_trl.errors import ConfigError
    from snake_trl.train.checkpoints import load_checkpoint

    ckpt = load_checkpoint(ROOT / "artifacts/deep_rl/residual/best/last.pt")
    ckpt["best_score"] = float("nan")
    torch.save(ckpt, tmp_path / "x.pt")
    with pytest.raises(ConfigError, match="out of range or unknown: best_score"):
        load_checkpoint(tmp_path / "x.pt")
    for dt in (-1.0, float("nan"), 0):
        with pytest.raises(ValueError, match="dt=.* is out of range; accepted: None or a number"):
            EpisodeEnergy(dt=dt)


def test_resuming_an_evolution_strategy_s_checkpoint_says_what_it_is(tmp_path):
    from snake_trl.errors import ConfigError
    from snake_trl.train.checkpoints import load_checkpoint

    es = ROOT / "artifacts/energy_saving/best/last.pt"
    with pytest.raises(ConfigError, match="is es_snake's, which has no training state to resume"):
        load_checkpoint(es, for_resume=True)


def test_a_run_directory_with_fields_of_the_wrong_type_is_not_finished(tmp_path):
    from snake_trl.infra.rundir import finished_run, read_eval
    from snake_trl.infra.status import attempts_of

    zipfile.ZipFile((tmp_path / "last.pt"), "w").close()  # an intact archive
    (tmp_path / "eval.json").write_text(json.dumps({"frames": "128", "summary": {}}))
    assert read_eval(tmp_path) is None, "frames as text is no evaluation"
    (tmp_path / "eval.json").write_text(json.dumps({"frames": 128, "summary": {}}))
    (tmp_path / "config.json").write_text(json.dumps({"collector": 5}))
    assert finished_run(tmp_path), "a group that is not a mapping records no budget"
    attempts = [{}, 3, {"status": "ok"}, {"status": "ok", "seconds": "x", "host": "h"}]
    assert attempts_of({"status": "failed", "attempts": attempts}) == [
        {"status": "ok", "seconds": None, "host": None},
        {"status": "ok", "seconds": None, "host": "h"},
    ], "each kept attempt has its seconds (a number or None) and host"


def test_a_folder_that_names_no_seed_is_left_out_with_a_warning(tmp_path):
    from snake_trl.infra.rundir import finished_seeds, run_seed

    assert run_seed(tmp_path / "ppo__paper__s12") == 12
    assert run_seed(tmp_path / "ppo__paper__sX") is None and run_seed("__s3") is None
    for name in ("ppo__paper__s1", "ppo__paper__sX"):
        (tmp_path / name).mkdir()
        zipfile.ZipFile((tmp_path / name / "last.pt"), "w").close()  # an intact archive
        (tmp_path / name / "eval.json").write_text(json.dumps({"frames": 1, "summary": {}}))
    with pytest.warns(UserWarning, match="sX is not a run of a seed"):
        assert [d.name for d in finished_seeds(tmp_path)] == ["ppo__paper__s1"]


def test_the_report_pools_only_runs_of_one_body(monkeypatch, tmp_path):
    from snake_trl.studies import records

    envs = {
        "a__s0": {"num_joints": 17, "action_mode": "omega", "reset_noise": 0.05},
        "a__s1": {"num_joints": 17, "action_mode": "omega", "reset_noise": 0.0},
        "a__s2": {"num_joints": 5, "action_mode": "omega", "reset_noise": 0.05},
        "a__s3": {"num_joints": 17, "action_mode": "residual", "reset_noise": 0.05},
    }
    monkeypatch.setattr(records, "training_env", lambda run: envs[run.name])
    runs = [tmp_path / name for name in envs]
    with pytest.warns(UserWarning, match="another body or task"):
        kept = records.one_body(runs, 17)
    assert [r.name for r in kept] == ["a__s0", "a__s1"], "the start's noise may differ"


@pytest.mark.parametrize(
    ("script", "args", "message"),
    [
        (
            "plot_curves.py",
            ["artifacts/deep_rl/residual/best", "--out", "p.unknownext"],
            "has no image suffix",
        ),
        ("evaluate.py", ["x.pt", "--episodes", "99999999999"], "accepted: 1-10000"),
        ("evaluate.py", ["", "--video", "none"], "'' is not accepted; accepted: a path"),
        ("sweep.py", ["--out", "", "--dry-run"], "'' is not accepted; accepted: a path"),
    ],
)
def test_second_probe_bad_input_is_one_line_with_exit_2(script, args, message):
    test_bad_input_is_one_line_with_exit_2(script, args, message)


@pytest.mark.parametrize(
    ("text", "message"),
    [("num_joints = \n", "is not valid TOML"), ("base = 5\n", "base = 5 is not a preset")],
)
def test_a_preset_file_that_does_not_parse_is_named(tmp_path, text, message):
    from snake_trl.sim.config import load_preset

    (tmp_path / "p.toml").write_text(text)
    with pytest.raises(ValueError, match=message):
        load_preset(str(tmp_path / "p.toml"))
    (tmp_path / "ok.toml").write_text('base = "paper"\nnum_joints = 9\n')
    assert load_preset(tmp_path / "ok.toml")["num_joints"] == 9, "a Path names a file too"
    (tmp_path / "b.toml").write_bytes(b"\xff\xfe = 1\n")
    with pytest.raises(ValueError, match="is not text"):
        load_preset(str(tmp_path / "b.toml"))


def test_a_device_this_torch_lacks_is_one_line():
    from snake_trl import SnakeEnv
    from snake_trl.errors import ConfigError

    with pytest.raises(ConfigError, match="device='nonsense' is not usable here"):
        SnakeEnv(device="nonsense")  # torch raised its own RuntimeError or AssertionError


def test_plot_of_a_run_with_no_finished_training_episode_plots_its_evaluations(tmp_path):
    """The README's 2000-frame run ends no training episode: `plot <run>` says so and plots
    the evaluation return instead of failing; a metric asked for by name is not replaced."""
    run = tmp_path / "run"
    (run / "logs" / "scalars" / "eval").mkdir(parents=True)
    (run / "config.json").write_text("{}")
    (run / "logs" / "scalars" / "eval" / "episode_return.csv").write_text("1000,-5.0\n2000,-3.0\n")
    proc = run_in_process("plot_curves.py", str(run))
    assert proc.returncode == 0, proc.stderr
    assert "plotting eval/episode_return" in proc.stdout
    assert (run / "eval_episode_return.png").stat().st_size > 1000
    proc = run_in_process("plot_curves.py", str(run), "--metric", "train/episode_return")
    assert proc.returncode == 2 and "has logged no 'train/episode_return'" in proc.stderr


@pytest.mark.parametrize(
    ("text", "said"),
    [
        ('base = "nope"\n', ": base = 'nope': preset 'nope' is not known"),
        ('base = "paper"\nnum_joints = 1\n', ": num_joints=1 is out of range"),
    ],
)
def test_a_preset_file_that_cannot_be_built_is_named(tmp_path, text, said):
    from snake_trl import SnakeConfig

    path = tmp_path / "mine.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match="accepted") as caught:
        SnakeConfig.from_preset(str(path))
    assert str(caught.value).startswith(f"preset {str(path)!r}") and said in str(caught.value)


@pytest.mark.parametrize(
    ("arg", "said"),
    [
        ("env=3", "(from env=3)"),
        ("loss.epochs=null", "(from loss.epochs=null)"),
        ("env.overrides.bogus=3", "env.overrides.bogus=3 is not a SnakeConfig field; accepted: "),
    ],
)
def test_a_training_setting_that_cannot_merge_names_the_argument(arg, said):
    import importlib

    from snake_trl.errors import ConfigError
    from snake_trl.train.parsing import parse_config

    config = importlib.import_module("snake_trl.recipes.ppo_snake").Config
    with pytest.raises(ConfigError) as caught:
        parse_config(config, [arg]).env.snake()
    assert said in str(caught.value)


def test_a_curve_of_one_evaluation_shows_its_point(tmp_path):
    """A metric logged once is drawn as a marker: a line through one point draws nothing."""
    import matplotlib.pyplot as plt

    from snake_trl.studies.plots import curve_band

    run = tmp_path / "run"
    (run / "logs" / "scalars" / "eval").mkdir(parents=True)
    (run / "logs" / "scalars" / "eval" / "episode_return.csv").write_text("2000,-3.0\n")
    fig, ax = plt.subplots()
    curve_band(ax, [run], "eval/episode_return", bins=30)
    (line,) = ax.get_lines()
    assert line.get_marker() == "o" and list(line.get_ydata()) == [-3.0]
    plt.close(fig)


def test_a_checkpoint_label_that_is_not_text_and_a_policy_for_no_env_are_one_line(tmp_path):
    import torch

    from snake_trl import serpenoid_policy
    from snake_trl.errors import ConfigError
    from snake_trl.train.checkpoints import load_checkpoint

    ckpt = load_checkpoint(ROOT / "artifacts/energy_saving/best/last.pt")
    for label in (123, "", "x" * 101, "a\nb", "a\x00b"):  # a newline would split its summary
        torch.save({**ckpt, "label": label}, tmp_path / "label.pt")
        with pytest.raises(ConfigError, match="out of range or unknown: label"):
            load_checkpoint(tmp_path / "label.pt")
    with pytest.raises(TypeError, match="env='notanenv' is not accepted; accepted: a SnakeEnv"):
        serpenoid_policy("notanenv")


def test_a_checkpoint_with_a_flipped_bit_or_given_as_no_path_is_one_line(tmp_path):
    import struct
    import zipfile

    import torch

    from snake_trl.errors import ConfigError
    from snake_trl.train.checkpoints import load_checkpoint

    path = tmp_path / "last.pt"
    torch.save({"actor": {"w": torch.arange(4096.0)}, "env_kwargs": {}}, path)
    raw = bytearray(path.read_bytes())
    entry = max(zipfile.ZipFile(path).infolist(), key=lambda i: i.file_size)  # the weights
    name, extra = struct.unpack("<HH", raw[entry.header_offset + 26 : entry.header_offset + 30])
    raw[entry.header_offset + 30 + name + extra + entry.file_size // 2] ^= 0x01
    path.write_bytes(bytes(raw))
    with pytest.raises(ConfigError, match=r"is corrupt: .* fails its CRC check"):
        load_checkpoint(path)  # torch itself reads the flipped weight without a word
    for bad in (None, 3):
        with pytest.raises(TypeError, match=rf"checkpoint={bad!r} .* accepted: a str or os.Path"):
            load_checkpoint(bad)


@pytest.mark.parametrize(
    ("kwargs", "said"),
    [
        ({"omega_range": "02"}, "omega_range='02' is not a (low, high) pair of numbers"),
        ({"omega_range": (False, True)}, "is not a (low, high) pair of numbers"),
        ({"omega_range": {0: 1, 2: 3}}, "is not a (low, high) pair of numbers"),
        ({"amplitude_shape": {1: 2}}, "amplitude_shape={1: 2} is not accepted; accepted: a list"),
        ({"omega_range": (-1e300, 1e300)}, "accepted: finite low < high (float32: |x| <= 3.4e+38)"),
        ({"goal_reward": 1e308}, "goal_reward=1e+308 is out of range; accepted: a finite number"),
        ({"action_mode": ["omega"]}, "action_mode=['omega'] is not known; accepted: omega"),
    ],
)
def test_a_value_that_only_iterates_or_overflows_float32_is_refused_by_name(kwargs, said):
    """Text, booleans and mappings iterate like a pair, and 1e300 is finite only as a float64:
    each used to be taken (a run trained on "02" as (0, 2), a spec of +-inf sampled NaN)."""
    from snake_trl import SnakeConfig
    from snake_trl.errors import ConfigError

    with pytest.raises(ConfigError) as caught:
        SnakeConfig(**kwargs)
    assert said in str(caught.value)


def test_a_nested_override_s_error_names_the_override_not_the_preset():
    from snake_trl.errors import ConfigError
    from snake_trl.train.config import EnvConfig

    with pytest.raises(ConfigError) as caught:
        EnvConfig(overrides={"reward_weights": {"progress": "abc"}})
    assert str(caught.value).startswith("env.overrides.reward_weights.progress='abc'")


def test_the_library_helpers_name_a_bad_argument_and_take_numpy_numbers():
    import copy
    import pickle

    import gymnasium
    import numpy as np
    import torch

    from snake_trl import SnakeConfig, SnakeEnv, serpenoid_policy
    from snake_trl.errors import ConfigError
    from snake_trl.sim.metrics import episode_metrics, evaluate, summarize
    from snake_trl.sim.serpenoid import serpenoid_angles
    from snake_trl.sim.single import SnakeCore
    from snake_trl.sim.transforms import EpisodeEnergy

    env = SnakeEnv(num_joints=5, seed=0, max_episode_steps=3, action_mode="joints")
    try:
        with pytest.raises(ConfigError, match="amplitude='x' is out of range; accepted"):
            serpenoid_policy(env, amplitude="x")
        with pytest.raises(ConfigError, match="omega=nan is out of range"):
            serpenoid_policy(env, omega=float("nan"))
        for args, said in (
            ((torch.zeros(1), 0, 0.1, 1.0, 0.4), "num_joints=0 is out of range"),
            (([0.0], 5, 0.1, 1.0, 0.4), "time_s=[0.0] is not accepted; accepted: a float tensor"),
            ((torch.zeros(1), 5, "a", 1.0, 0.4), "amplitude='a' is out of range"),
        ):
            with pytest.raises((ConfigError, TypeError), match=re.escape(said)):
                serpenoid_angles(*args)
        for bad in ([], [{}]):
            with pytest.raises(ValueError, match="is not accepted; accepted: one or more"):
                summarize(bad)
        with pytest.raises(ConfigError, match="steps=0 is out of range"):
            episode_metrics(
                reached=True,
                steps=0,
                dt=0.03,
                progress_m=1.0,
                joint_energy_j=[0.0],
                abs_energy_j=0.0,
                total_mass_kg=1.0,
                episode_return=0.0,
            )
        with pytest.raises(TypeError, match="accepted: a SnakeConfig"):
            SnakeCore({"num_joints": 5})
        with pytest.raises(TypeError, match="accepted: a SnakeConfig"):
            SnakeEnv.from_config({"num_joints": 5})
        with pytest.raises(ConfigError, match="gamma=2 is out of range"):
            SnakeConfig().horizon(2)
        assert len(evaluate(env, serpenoid_policy(env), episodes=np.int64(1))) == 1
        assert env.render(snake=np.int64(0)).ndim == 3
        assert EpisodeEnergy(dt=np.float32(0.03)).dt == pytest.approx(0.03)
        with pytest.raises(ValueError, match="dt=True is out of range"):
            EpisodeEnergy(dt=True)
        td = env.reset()
        td["action"] = torch.zeros(env.action_spec.shape, device="meta")
        with pytest.raises(ValueError, match="action on device 'meta' is not accepted"):
            env.step(td)
        with pytest.raises(TypeError, match="a SnakeEnv is not copied"):
            copy.deepcopy(env)
        with pytest.raises(TypeError, match="a SnakeEnv is not pickled"):
            pickle.dumps(env)
    finally:
        env.close()
    with pytest.raises(ValueError, match="preset '' is not known; accepted"):
        gymnasium.make("snake_trl/Snake-v1", preset="")


def test_a_symlink_loop_as_a_run_or_an_output_is_one_line(tmp_path):
    loop = tmp_path / "loop"
    loop.symlink_to(loop)  # a link to itself
    for script, args in (
        ("plot_curves.py", [str(loop)]),
        ("ppo_snake.py", [f"logger.run_dir={loop / 'run'}"]),
        ("sweep.py", ["--out", str(loop), "--dry-run"]),
    ):
        proc = run_in_process(script, *args)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
        assert (
            "Symlink loop from" in proc.stderr and "accepted: a path whose links end" in proc.stderr
        )
