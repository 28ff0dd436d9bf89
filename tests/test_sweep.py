import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from conftest import ROOT, run_in_process, run_script

from snake_trl.infra.grid import RunSpec, expand_grid, parse_ints
from snake_trl.infra.sweep import STARTED, read_status, run_sweep

# A stand-in recipe: seed 1 crashes, seed 2 dies part-way once (leaving last.pt), the rest
# finish; every call is appended to calls.txt next to the run directories.
FAKE_RECIPE = textwrap.dedent(
    """
    import json, sys
    from pathlib import Path
    from zipfile import ZipFile
    args = dict(a.split("=", 1) for a in sys.argv[1:])
    run = Path(args["logger.run_dir"])
    with (run.parent / "calls.txt").open("a") as f:
        f.write(run.name + (" resume" if "resume" in args else "") + "\\n")
    if args["seed"] == "1":
        sys.exit("error: injected failure")
    if args["seed"] == "2" and "resume" not in args:
        ZipFile(run / "last.pt", "w").close()  # an intact archive, as a checkpoint is
        sys.exit(-9)
    ZipFile(run / "last.pt", "w").close()  # an intact archive, as a checkpoint is
    (run / "eval.json").write_text(json.dumps({"frames": 1, "summary": {"reach_rate": 1.0}}))
    """
)


@pytest.fixture
def fake_command(tmp_path):
    script = tmp_path / "fake_recipe.py"
    script.write_text(FAKE_RECIPE)

    def command(spec: RunSpec, run_dir: Path) -> list[str]:
        return [sys.executable, str(script), *spec.recipe_args(run_dir)]

    return command


def calls(root: Path) -> list[str]:
    return (root / "calls.txt").read_text().splitlines()


def test_grid_expands_every_combination_in_order():
    specs = expand_grid(
        ["ppo_snake", "trpo_snake"], ["paper"], [0, 1], joints=[5, 10], args=["a=1"]
    )
    assert [s.name for s in specs] == [
        "ppo_snake__paper__n05__s0",
        "ppo_snake__paper__n05__s1",
        "ppo_snake__paper__n10__s0",
        "ppo_snake__paper__n10__s1",
        "trpo_snake__paper__n05__s0",
        "trpo_snake__paper__n05__s1",
        "trpo_snake__paper__n10__s0",
        "trpo_snake__paper__n10__s1",
    ]
    args = specs[2].recipe_args(Path("out/run"))
    assert args[:3] == ["seed=0", "env.preset=paper", "env.overrides.num_joints=10"]
    assert "a=1" in args and "logger.run_dir=out/run" in args
    # without a joints axis the preset's own count stands
    (only,) = expand_grid(["ppo_snake"], ["paper_joints"], [3])
    assert only.name == "ppo_snake__paper_joints__s3"
    assert not any("num_joints" in a for a in only.recipe_args(Path("r")))


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"recipes": []}, "recipes=[] is empty"),
        ({"seeds": []}, "seeds=[] is empty"),
        ({"joints": [1, 5]}, "joints=[1] are out of range"),
        ({"seeds": [0, 0]}, "repeats the run ppo_snake__paper__s0"),
    ],
)
def test_bad_grids_are_refused(kwargs, message):
    axes = {"recipes": ["ppo_snake"], "presets": ["paper"], "seeds": [0], **kwargs}
    with pytest.raises(ValueError, match=re.escape(message)):
        expand_grid(**axes)


def test_parse_ints():
    assert parse_ints("0-3") == [0, 1, 2, 3]
    assert parse_ints("5,10,17") == [5, 10, 17]
    assert parse_ints("5-7,12") == [5, 6, 7, 12]
    with pytest.raises(ValueError, match="'ten' is not accepted"):
        parse_ints("ten")


def test_a_crash_is_recorded_and_the_rest_finish_then_a_rerun_does_only_what_is_missing(
    tmp_path, fake_command
):
    root = tmp_path / "sweep"
    specs = expand_grid(["fake"], ["paper"], [0, 1, 2, 3])
    results = run_sweep(specs, root, fake_command, jobs=2, progress=False)

    assert {k: v["status"] for k, v in results.items()} == {
        "fake__paper__s0": "ok",
        "fake__paper__s1": "failed",
        "fake__paper__s2": "failed",
        "fake__paper__s3": "ok",
    }
    crashed = read_status(root / "fake__paper__s1")
    assert "injected failure" in crashed["error"] and crashed["returncode"] == 1
    assert crashed["spec"]["seed"] == 1
    assert (root / "fake__paper__s2" / "last.pt").is_file()
    assert sorted(calls(root)) == [f"fake__paper__s{i}" for i in range(4)]

    # the re-run skips the two finished runs, resumes the killed one, retries the crashed one
    (root / "calls.txt").unlink()
    results = run_sweep(specs, root, fake_command, jobs=2, progress=False)
    assert sorted(calls(root)) == ["fake__paper__s1", "fake__paper__s2 resume"]
    assert results["fake__paper__s2"]["status"] == "ok"
    assert results["fake__paper__s1"]["status"] == "failed"
    log = (root / "fake__paper__s2" / "log.txt").read_text()
    assert log.count("$ ") == 2 and "resume=" in log.splitlines()[-1]
    # the resumed run's status keeps both attempts, and the compute of both
    resumed = read_status(root / "fake__paper__s2")
    assert [a["status"] for a in resumed["attempts"]] == ["failed", "ok"]
    assert resumed["total_seconds"] == pytest.approx(
        sum(a["seconds"] for a in resumed["attempts"]), abs=0.11
    )
    assert resumed["seconds"] == resumed["attempts"][-1]["seconds"]


def test_a_run_that_cannot_start_is_recorded(tmp_path):
    specs = expand_grid(["fake"], ["paper"], [0, 1])

    def command(spec, run_dir):
        return ["/nonexistent/python"] if spec.seed == 0 else [sys.executable, "-c", "pass"]

    results = run_sweep(specs, tmp_path, command, jobs=1, progress=False)
    assert results["fake__paper__s0"]["status"] == "failed"
    assert "nonexistent" in results["fake__paper__s0"]["error"]
    # exit 0 without an eval.json is not a finished run
    assert results["fake__paper__s1"]["status"] == "failed"
    assert "exit code 0" in results["fake__paper__s1"]["error"]


def test_unknown_backend_is_refused(tmp_path, fake_command):
    with pytest.raises(ValueError, match="backend='slurm' is not known; accepted: local, ray"):
        run_sweep([], tmp_path, fake_command, backend="slurm")


@pytest.mark.slow
def test_a_two_run_sweep_on_a_local_ray_instance(tmp_path, fake_command):
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        specs = expand_grid(["fake"], ["paper"], [0, 1])
        results = run_sweep(specs, tmp_path, fake_command, backend="ray", progress=False)
    finally:
        ray.shutdown()
    assert results["fake__paper__s0"]["status"] == "ok"
    assert results["fake__paper__s1"]["status"] == "failed"
    assert json.loads((tmp_path / "fake__paper__s0" / "eval.json").read_text())
    assert sorted(calls(tmp_path)) == ["fake__paper__s0", "fake__paper__s1"]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--recipes", "nope"], "--recipes ['nope'] are not training recipes"),
        (["--recipes", "evaluate"], "accepted: ppo_snake, trpo_snake"),
        (["seed=5"], "overrides ['seed=5'] set what the sweep sets"),
        (["--seeds", "ten"], "argument --seeds: 'ten' is not accepted"),
        (["--seeds", "0-1000000000", "--dry-run"], "has over 10000 values"),
        (["--jobs", "0"], "--jobs=0 is out of range; accepted: >= 1"),
        (["--joints", "1-3"], "'1-3' is out of range; accepted: integers in [2, 64]"),
        (["--joints", "70"], "'70' is out of range"),
        (["--presets", "nope"], "preset 'nope' is not known"),
        (["loss.gama=0.9"], "gama"),
        (["env.num_workers=0"], "env.num_workers=0 is out of range"),
        (["env.num_workers=abc"], "env.num_workers"),
        (["env.overrides.num_joints=70"], "num_joints=70 is out of range"),
        (["model.feedback_init=no.pt", "--dry-run"], "feedback_init='no.pt' is not a file"),
        (["--presets", "paper", "loss.epochs=2"], "--recipes/--presets took ['loss.epochs=2']"),
        (  # a field of PPO's alone: the recipe that refuses it is named
            ["loss.clip_epsilon=0.1", "--recipes", "ppo_snake", "trpo_snake"],
            "trpo_snake (run trpo_snake__paper__s0): Key 'clip_epsilon' not in",
        ),
    ],
)
def test_sweep_cli_bad_input_is_a_one_line_error(tmp_path, args, message):
    proc = run_in_process("sweep.py", "--out", str(tmp_path), *args)
    assert proc.returncode == 2
    assert message in proc.stderr.strip().splitlines()[-1]


def test_a_sweep_inside_a_run_directory_is_refused_before_a_dry_run(tmp_path):
    (tmp_path / "config.json").write_text("{}")  # tmp_path holds a run: its files and logs
    (tmp_path / "logs").mkdir()
    proc = run_in_process("sweep.py", "--out", str(tmp_path / "sweep"), "--dry-run")
    assert proc.returncode == 2 and "lies inside the run directory" in proc.stderr, proc.stderr


@pytest.mark.slow
def test_sweep_cli_dry_run_lists_the_grid(tmp_path):
    proc = run_script(
        "sweep.py", "--out", str(tmp_path), "--joints", "5,10", "--seeds", "0-1", "--dry-run"
    )
    assert proc.stdout.split() == [
        "ppo_snake__paper__n05__s0",
        "ppo_snake__paper__n05__s1",
        "ppo_snake__paper__n10__s0",
        "ppo_snake__paper__n10__s1",
    ]
    assert not any(tmp_path.iterdir()), "a dry run writes nothing"


def test_a_corrupt_status_on_a_finished_run_never_retrains_it(tmp_path, fake_command):
    root = tmp_path / "sweep"
    specs = expand_grid(["fake"], ["paper"], [0])
    run_sweep(specs, root, fake_command, progress=False)
    run = root / "fake__paper__s0"
    finished = {p.name: p.read_bytes() for p in run.iterdir() if p.name != "status.json"}
    (run / "status.json").write_text('{"status": "o')  # cut off mid-write by another tool
    (root / "calls.txt").unlink()
    results = run_sweep(specs, root, fake_command, progress=False)
    assert not (root / "calls.txt").exists(), "the finished run was not started again"
    assert results["fake__paper__s0"]["status"] == "ok"
    assert "status.json was unreadable" in read_status(run)["recovered"]
    assert {p.name: p.read_bytes() for p in run.iterdir() if p.name != "status.json"} == finished


def test_a_run_an_orphan_finished_is_timed_from_its_files_not_as_0_s(tmp_path, fake_command):
    """A sweep killed with -9 leaves its recipe running (it holds the lock) and never records
    how that attempt ended; the next sweep finds the run finished and records the attempt with
    the time from the log's start line to eval.json, not as an attempt of 0 s."""
    root = tmp_path / "sweep"
    specs = expand_grid(["fake"], ["paper"], [0])
    run_sweep(specs, root, fake_command, progress=False)
    run = root / "fake__paper__s0"
    log = (run / "log.txt").read_text()
    assert log.startswith(STARTED)
    # the killed sweep recorded an earlier stopped attempt only; its orphan started at t0 and
    # wrote eval.json 42 s later
    stopped = {"status": "stopped", "seconds": 5.0, "host": "h"}
    (run / "status.json").write_text(json.dumps({"status": "stopped", "attempts": [stopped]}))
    t0 = (run / "eval.json").stat().st_mtime - 42.0
    (run / "log.txt").write_text(log + f"{STARTED}{t0:.1f} on orphan-host\n$ recipe\n")
    (root / "calls.txt").unlink()
    run_sweep(specs, root, fake_command, progress=False)
    assert not (root / "calls.txt").exists(), "the finished run was not started again"
    status = read_status(run)
    *_, unseen = status["attempts"]
    assert status["attempts"][0] == stopped and len(status["attempts"]) == 2
    assert unseen["status"] == "ok" and unseen["host"] == "orphan-host"
    assert abs(unseen["seconds"] - 42.0) < 0.2 and "orphan" in unseen["note"]
    assert abs(status["total_seconds"] - 47.0) < 0.2
    # a run that its last attempt already finished gets no new attempt on a re-check
    (run / "status.json").write_text(json.dumps({"status": "stopped", "attempts": [unseen]}))
    run_sweep(specs, root, fake_command, progress=False)
    assert read_status(run)["attempts"] == [unseen]
    # an extension whose sweep was killed: the recorded ok attempt started earlier than the
    # orphan that finished the larger budget, which is recorded too
    later = t0 + 20.0
    log = (run / "log.txt").read_text()
    (run / "log.txt").write_text(log + f"{STARTED}{later:.1f} on orphan-host\n$ recipe\n")
    (run / "status.json").write_text(json.dumps({"status": "stopped", "attempts": [unseen]}))
    run_sweep(specs, root, fake_command, progress=False)
    *_, extension = read_status(run)["attempts"]
    assert extension["started"] == round(later, 1) and abs(extension["seconds"] - 22.0) < 0.2


def test_a_run_killed_before_its_first_checkpoint_is_restarted_and_its_files_kept(
    tmp_path, fake_command
):
    root = tmp_path / "sweep"
    run = root / "fake__paper__s0"
    run.mkdir(parents=True)
    (run / "config.json").write_text("{}")  # started, then killed before last.pt
    results = run_sweep(expand_grid(["fake"], ["paper"], [0]), root, fake_command, progress=False)
    assert results["fake__paper__s0"]["status"] == "ok"
    (kept,) = (run / "abandoned").iterdir()
    assert (kept / "config.json").read_text() == "{}"


SLOW_SWEEP = textwrap.dedent(
    """
    import sys
    from pathlib import Path
    from snake_trl.infra.grid import expand_grid
    from snake_trl.infra.sweep import run_sweep
    script = Path({root!r}) / "slow_recipe.py"
    def command(spec, run_dir):
        return [sys.executable, str(script), *spec.recipe_args(run_dir)]
    specs = expand_grid(["fake"], ["paper"], [0, 3])
    results = run_sweep(specs, Path({root!r}) / "sweep", command, jobs=2, progress=False)
    print(sorted((k, v["status"]) for k, v in results.items()))
    """
)


def test_two_sweeps_on_one_directory_train_each_run_once(tmp_path):
    code = SLOW_SWEEP.format(root=str(tmp_path))
    (tmp_path / "slow_recipe.py").write_text("import time; time.sleep(1.5)\n" + FAKE_RECIPE)
    procs = [
        subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=120)[0] for p in procs]
    assert all(p.returncode == 0 for p in procs), outs
    assert sorted(calls(tmp_path / "sweep")) == ["fake__paper__s0", "fake__paper__s3"]
    for name in ("fake__paper__s0", "fake__paper__s3"):
        assert read_status(tmp_path / "sweep" / name)["status"] == "ok"
        assert (tmp_path / "sweep" / name / "log.txt").read_text().count("$ ") == 1
    assert not list((tmp_path / "sweep").glob("*/run.lock")), "every lock was released"


SLEEPER = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    args = dict(a.split("=", 1) for a in sys.argv[1:])
    (Path(args["logger.run_dir"]) / "started").write_text("")
    time.sleep(60)
    """
)


def _start_sweep(tmp_path, recipe: str, **popen) -> subprocess.Popen:
    """A one-at-a-time sweep of two runs of `recipe`, once its first run's process is running."""
    (tmp_path / "slow_recipe.py").write_text(recipe)
    code = SLOW_SWEEP.format(root=str(tmp_path)).replace("jobs=2", "jobs=1")
    proc = subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, **popen
    )
    for _ in range(600):
        if list((tmp_path / "sweep").glob("*/started")):
            break
        time.sleep(0.05)
    return proc


def test_ctrl_c_stops_a_local_sweep_without_starting_the_queued_runs(tmp_path):
    proc = _start_sweep(
        tmp_path,
        SLEEPER,
        start_new_session=True,
        # a shell's background job ignores SIGINT, and the ignoring is inherited: undo it
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    sweep = tmp_path / "sweep"
    os.killpg(proc.pid, signal.SIGINT)  # a terminal's Ctrl-C reaches the whole group
    proc.communicate(timeout=50)
    assert proc.returncode != 0
    assert sorted(p.parent.name for p in sweep.glob("*/started")) == ["fake__paper__s0"]
    assert not (sweep / "fake__paper__s3" / "log.txt").exists(), "the queued run never started"


def test_sigint_to_the_sweep_alone_is_passed_on_to_its_runs(tmp_path):
    """`kill -INT <sweep>` reaches the sweep's process only (not a terminal's Ctrl-C to the
    group): it passes the signal on, so its runs stop too and it does not wait for them."""
    proc = _start_sweep(
        tmp_path,
        SLEEPER,
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    time.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    sent = time.monotonic()
    proc.communicate(timeout=50)
    assert proc.returncode != 0 and time.monotonic() - sent < 20, "the sleeping run was stopped"
    run = tmp_path / "sweep" / "fake__paper__s0"
    assert read_status(run)["status"] == "stopped"
    assert not (tmp_path / "sweep" / "fake__paper__s3" / "log.txt").exists(), "never started"


STOPPABLE = textwrap.dedent(
    """
    import signal, sys, time
    from pathlib import Path
    from zipfile import ZipFile
    args = dict(a.split("=", 1) for a in sys.argv[1:])
    run = Path(args["logger.run_dir"])
    def stop(signum, frame):  # as the recipes do: checkpoint, then exit
        ZipFile(run / "last.pt", "w").close()  # an intact archive, as a checkpoint is
        sys.exit(1)
    signal.signal(signal.SIGTERM, stop)
    (run / "started").write_text("")
    time.sleep(60)
    """
)


def test_sigterm_stops_a_background_sweep_and_each_stopped_run_records_its_attempt(tmp_path):
    proc = _start_sweep(
        tmp_path,
        STOPPABLE,
        stderr=subprocess.PIPE,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),  # as under nohup &
    )
    run = tmp_path / "sweep" / "fake__paper__s0"
    time.sleep(0.3)
    proc.terminate()  # to the sweep's process only: it passes the stop on to its runs
    _, err = proc.communicate(timeout=50)
    assert proc.returncode != 0 and "KeyboardInterrupt: stopped by SIGTERM" in err
    assert "SIGINT is ignored here (a background job" in err and f"kill {proc.pid}" in err
    status = read_status(run)
    assert status["status"] == "stopped" and (run / "last.pt").is_file()
    (attempt,) = status["attempts"]
    assert attempt["status"] == "stopped" and attempt["seconds"] >= 0.3
    assert not (tmp_path / "sweep" / "fake__paper__s3" / "log.txt").exists(), "never started"


TINY_PPO = [  # one 64-frame batch of the PPO recipe: 4 snakes x 16 steps, 5 joints
    "env.overrides.num_joints=5",
    "env.overrides.max_episode_steps=40",
    "collector.frames_per_batch=64",
    "env.num_envs=4",
    "collector.total_frames=64",
    "loss.epochs=1",
    "loss.mini_batch_size=64",
]


@pytest.mark.slow
def test_a_real_recipe_runs_under_the_sweeps_lock(tmp_path):
    """The sweep holds each run's lock and the recipe it starts inherits it."""
    root = ROOT / "recipes"
    specs = expand_grid(["ppo_snake"], ["paper"], [0], args=[*TINY_PPO, "env.num_workers=1"])

    def command(spec, run_dir):
        return [sys.executable, str(root / "ppo_snake.py"), *spec.recipe_args(run_dir)]

    results = run_sweep(specs, tmp_path, command, cwd=ROOT, progress=False)
    assert results["ppo_snake__paper__s0"]["status"] == "ok", results
    assert not (tmp_path / "ppo_snake__paper__s0" / "run.lock").exists()


@pytest.mark.slow
def test_a_sweep_joins_a_token_authenticated_ray_cluster(tmp_path):
    """`ray start` with token authentication; the sweep connects with RAY_AUTH_TOKEN, as Ray
    documents, and without the token it is a one-line error that says how to give it."""
    pytest.importorskip("ray")
    import secrets
    import shutil
    import socket
    import tempfile

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    token = secrets.token_hex(16)
    home = tmp_path / "home"
    home.mkdir()
    env = {**os.environ, "HOME": str(home), "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": token}
    ray_bin = str(Path(sys.executable).with_name("ray"))
    short = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # Ray's sockets need a short path
    start = [
        ray_bin,
        "start",
        "--head",
        f"--port={port}",
        "--node-ip-address=127.0.0.1",
        "--num-cpus=1",
        "--include-dashboard=false",
        f"--temp-dir={short}",
    ]
    subprocess.run(start, env=env, check=True, capture_output=True, timeout=120)
    try:
        args = [
            "--out",
            str(tmp_path / "sweep"),
            "--ray-address",
            f"127.0.0.1:{port}",
            *TINY_PPO,
            "--presets",
            "paper",
        ]

        def sweep(environ):
            command = [sys.executable, str(ROOT / "recipes" / "sweep.py"), *args]
            return subprocess.run(
                command, env=environ, capture_output=True, text=True, cwd=ROOT, timeout=300
            )

        proc = sweep(env)
        assert proc.returncode == 0, proc.stderr[-2000:]
        assert "1/1 runs ok" in proc.stdout
        proc = sweep({**env, "RAY_AUTH_TOKEN": "not-the-token"})
        assert proc.returncode == 2
        assert "RAY_AUTH_TOKEN=<the output of `ray get-auth-token`" in proc.stderr.splitlines()[-1]
    finally:
        subprocess.run([ray_bin, "stop", "--force"], env=env, capture_output=True, timeout=120)
        shutil.rmtree(short, ignore_errors=True)


@pytest.mark.parametrize(("given", "workers"), [([], 1), (["env.num_workers=2"], 2)])
def test_a_sweep_s_runs_collect_in_their_own_process_unless_told_otherwise(
    tmp_path, monkeypatch, given, workers
):
    import importlib.util

    spec = importlib.util.spec_from_file_location("sweep_cli", ROOT / "recipes" / "sweep.py")
    cli = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(cli)
    seen = {}

    def fake_run_sweep(specs, root, command, **kwargs):
        seen["cpus"] = kwargs["cpus_per_run"]
        seen["argv"] = command(list(specs)[0], root / "run")
        return {}

    monkeypatch.setattr(cli, "run_sweep", fake_run_sweep)
    assert cli.main(["--out", str(tmp_path), *given]) == 0
    assert seen["cpus"] == workers
    assert f"env.num_workers={workers}" in seen["argv"]


def test_a_ray_address_where_nothing_listens_is_a_one_line_error_within_seconds(tmp_path, capsys):
    import time

    from snake_trl.recipes import sweep as sweep_cli

    start = time.perf_counter()
    with pytest.raises(SystemExit) as exit_:
        sweep_cli.main(["--out", str(tmp_path / "s"), "--ray-address", "127.0.0.1:1"])
    assert exit_.value.code == 2 and time.perf_counter() - start < 30
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "cannot connect to the Ray cluster at 127.0.0.1:1: nothing answers" in err


BUDGET_RECIPE = textwrap.dedent(
    """
    import json, sys
    from pathlib import Path
    from zipfile import ZipFile
    args = dict(a.split("=", 1) for a in sys.argv[1:])
    run, frames = Path(args["logger.run_dir"]), int(args["collector.total_frames"])
    with (run.parent / "calls.txt").open("a") as f:
        f.write(f"{run.name} {frames}" + (" resume" if "resume" in args else "") + "\\n")
    config = {"seed": int(args["seed"]), "collector": {"total_frames": frames}}
    (run / "config.json").write_text(json.dumps(config))
    ZipFile(run / "last.pt", "w").close()  # an intact archive, as a checkpoint is
    (run / "eval.json").write_text(json.dumps({"frames": frames, "summary": {}}))
    """
)


def test_a_rerun_trusts_the_runs_files_and_settings_not_its_status(tmp_path):
    script = tmp_path / "budget_recipe.py"
    script.write_text(BUDGET_RECIPE)
    root = tmp_path / "sweep"

    def sweep(frames: int):
        specs = expand_grid(["fake"], ["paper"], [0], args=[f"collector.total_frames={frames}"])
        expected = {s.name: {"seed": 0, "collector": {"total_frames": frames}} for s in specs}

        def command(spec, run_dir):
            return [sys.executable, str(script), *spec.recipe_args(run_dir)]

        with contextlib.suppress(FileNotFoundError):
            (root / "calls.txt").unlink()
        results = run_sweep(specs, root, command, progress=False, expected=expected)
        assert results["fake__paper__s0"]["status"] == "ok"
        return calls(root) if (root / "calls.txt").exists() else []

    assert sweep(100) == ["fake__paper__s0 100"]
    assert sweep(100) == [], "finished with these settings: skipped"
    (root / "fake__paper__s0" / "eval.json").unlink()  # its status still says ok
    assert sweep(100) == ["fake__paper__s0 100 resume"], "lost its evaluation: resumed"
    assert sweep(200) == ["fake__paper__s0 200 resume"], "a larger budget: resumed to extend it"
    assert sweep(200) == []


def test_a_ray_address_where_another_service_listens_is_a_one_line_error_within_seconds(
    tmp_path, capsys
):
    """An HTTP server (Ray's dashboard is one) is not a Ray cluster: Ray would retry it for
    minutes; the sweep asks it the way a gRPC server must answer, and says so at once."""
    import http.server
    import threading
    import time

    from snake_trl.recipes import sweep as sweep_cli

    server = http.server.HTTPServer(("127.0.0.1", 0), http.server.BaseHTTPRequestHandler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        start = time.perf_counter()
        with pytest.raises(SystemExit) as exit_:
            address = f"127.0.0.1:{server.server_address[1]}"
            sweep_cli.main(["--out", str(tmp_path / "s"), "--ray-address", address])
        assert exit_.value.code == 2 and time.perf_counter() - start < 30
    finally:
        server.shutdown()
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "does not answer as a Ray cluster's GCS" in err


def test_an_ipv6_ray_address_is_read_without_its_brackets():
    from snake_trl.infra.sweep import ray_host_port

    assert ray_host_port("[::1]:6379") == ("::1", "6379")
    assert ray_host_port("ray://[fe80::1]:10001") == ("fe80::1", "10001")
    assert ray_host_port("10.0.0.2:6379") == ("10.0.0.2", "6379") and ray_host_port("auto") == (
        "",
        "",
    )
