import ast
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ROOT, run_in_process

from snake_trl import cli

BIN = Path(sys.executable).parent


@pytest.fixture(autouse=True)
def keep_argv0(monkeypatch):
    monkeypatch.setattr(sys, "argv", list(sys.argv))


def test_the_installed_command_lists_every_subcommand():
    out = subprocess.run(
        [BIN / "snake-trl", "--help"], capture_output=True, text=True, check=True
    ).stdout
    for command in cli.COMMANDS:
        assert command in out
    assert "(not installed)" not in out
    module = subprocess.run(
        [sys.executable, "-m", "snake_trl", "--version"], capture_output=True, text=True
    )
    assert module.returncode == 0 and module.stdout.startswith("snake-trl ")


@pytest.mark.parametrize("command", list(cli.COMMANDS))
def test_every_subcommand_has_help(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main([*command.split(), "--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert cli.summary(cli.COMMANDS[command]).split("`")[0][:30] in " ".join(out.split())


def test_unknown_and_incomplete_commands_are_one_line_errors(capsys):
    assert cli.main(["bogus"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'bogus' is not known; accepted: train ppo" in err
    assert cli.main(["train", "sac"]) == 2
    assert "'train sac' is not known" in capsys.readouterr().err
    assert cli.main(["train"]) == 2 and "train ppo" in capsys.readouterr().out
    assert cli.main([]) == 2


def test_a_training_subcommand_passes_bad_config_on_as_a_one_line_error(capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["train", "ppo", "collector.total_frames=0"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "collector.total_frames=0 is out of range" in err


@pytest.mark.parametrize("command", list(cli.COMMANDS))
def test_every_subcommand_answers_bad_arguments_with_an_error_line(command, capsys):
    bogus = "no_such.key=1" if command.startswith("train ") and command != "train es" else "--bogus"
    with pytest.raises(SystemExit) as exit_:
        code = cli.main([*command.split(), bogus])
        raise SystemExit(code)
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err and "error:" in err[-1], err  # argparse's usage, then its one error line
    assert "Traceback" not in "\n".join(err)


TRAINING = {"ppo_snake", "trpo_snake"}
"""The recipes that train with TorchRL: only they may load it before their arguments are read."""
PROBE = """
import runpy, sys
loaded = {}
for path in sys.argv[1:]:
    sys.argv = [path, "--no-such-flag"]
    try:
        runpy.run_path(path, run_name="__main__")
    except SystemExit:
        pass
    loaded[path] = "torchrl" in sys.modules or "torch" in sys.modules
print(sorted(p for p, heavy in loaded.items() if heavy))
"""


def test_recipes_that_do_not_train_refuse_bad_input_without_loading_torch():
    root = Path(__file__).resolve().parents[1] / "recipes"
    light = sorted(
        str(p) for p in root.glob("*.py") if p.stem not in TRAINING and p.stem != "__init__"
    )
    assert set(cli.COMMANDS.values()) - set(TRAINING) <= {Path(p).stem for p in light}
    out = subprocess.run([sys.executable, "-c", PROBE, *light], capture_output=True, text=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr[-2000:]


def test_a_config_file_gives_an_argparse_command_its_flags(tmp_path, capsys):
    import argparse

    parser = argparse.ArgumentParser(prog="x")
    parser.add_argument("runs", nargs="+")
    parser.add_argument("--out")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--best-out")
    parser.add_argument("--no-gif", action="store_true")
    config = tmp_path / "run.yaml"
    config.write_text("runs: [a, b]\nout: o\njobs: 3\nbest_out: best\nno_gif: true\n")
    args = cli.parse_args(parser, [f"config={config}", "--jobs", "4"])
    assert (args.runs, args.out, args.jobs, args.best_out, args.no_gif) == (
        ["a", "b"],
        "o",
        4,
        "best",
        True,
    )
    assert cli.parse_args(parser, ["a", "--out", "p"]).out == "p"  # no file: argparse alone
    more = cli.parse_args(parser, [f"config={config}", "c", "--jobs", "5", "d"])
    assert (more.runs, more.jobs) == (["a", "b", "c", "d"], 5), "the line's positionals follow"
    config.write_text("runs: [a]\nout: null\nno_gif: false\n")  # null and false: the defaults
    args = cli.parse_args(parser, [f"config={config}"])
    assert (args.out, args.no_gif) == (None, False)
    config.write_text("runs: [a]\nno_gif: 1\n")
    with pytest.raises(SystemExit):
        cli.parse_args(parser, [f"config={config}"])
    assert "no_gif=1; accepted: true or false" in capsys.readouterr().err
    config.write_text("outt: o\n")
    with pytest.raises(SystemExit) as exit_:
        cli.parse_args(parser, ["a", f"config={config}"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "'outt' is not a setting; accepted: best_out, jobs, no_gif, out, runs" in err


def test_a_bad_flag_value_from_a_config_file_names_the_file(tmp_path, capsys):
    import argparse

    parser = argparse.ArgumentParser(prog="x")
    parser.add_argument("--episodes", type=int, default=1)
    config = tmp_path / "run.yaml"
    config.write_text("episodes: ${oc.env:HOME}\n")  # argparse's own check
    with pytest.raises(SystemExit):
        cli.parse_args(parser, [f"config={config}"])
    said = capsys.readouterr().err
    assert f"invalid int value: '${{oc.env:HOME}}' (from config={config})" in said
    config.write_text("episodes: -1\n")
    args = cli.parse_args(parser, [f"config={config}"])
    with pytest.raises(SystemExit):  # the recipe's own check, after parsing
        parser.error(f"--episodes {args.episodes} is out of range; accepted: 1-10000")
    assert f"accepted: 1-10000 (from config={config})" in capsys.readouterr().err
    args = cli.parse_args(parser, [f"config={config}", "--episodes", "-2"])
    with pytest.raises(SystemExit):  # typed on the command line: no file to name
        parser.error(f"--episodes {args.episodes} is out of range; accepted: 1-10000")
    assert "(from" not in capsys.readouterr().err


def test_a_recipe_reads_its_flags_from_a_config_file(tmp_path):
    config = tmp_path / "frontier.yaml"
    config.write_text("joints: '17'\ntrials: 0\n")
    proc = run_in_process("frontier.py", f"config={config}")
    assert proc.returncode == 2 and "--trials=0" in proc.stderr.strip().splitlines()[-1]


def test_config_files_follow_one_rule_for_every_command(tmp_path, capsys):
    """``config=`` holds the command's own flags (a sweep's too: its runs get theirs in its
    ``overrides``), a list for a flag of one value is named, and the text is literal."""
    import argparse

    from snake_trl.recipes.ppo_snake import Config

    from snake_trl.cli import parse_args
    from snake_trl.train.parsing import parse_config

    parser = argparse.ArgumentParser(prog="x")
    parser.add_argument("checkpoint")
    parser.add_argument("--episodes", type=int, default=1)
    bad = tmp_path / "ev.yaml"
    bad.write_text("episodes: [1, 2]\n")
    with pytest.raises(SystemExit):
        parse_args(parser, ["ckpt.pt", f"config={bad}"])
    parser.add_argument("--out")
    capsys.readouterr()
    bad.write_text("out: {a: 1}\n")  # its text, "{'a': 1}", was taken for a path
    with pytest.raises(SystemExit):
        parse_args(parser, ["ckpt.pt", f"config={bad}"])
    assert "out={'a': 1} is not a value; accepted: a value or a list" in capsys.readouterr().err
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text(
        f"out: {tmp_path / 'sw'}\nseeds: 0-1\nrecipes: [ppo_snake]\npresets: [paper]\n"
        "overrides: [collector.total_frames=200]\n"
    )
    proc = run_in_process("sweep.py", f"config={sweep}", "--dry-run")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["ppo_snake__paper__s0", "ppo_snake__paper__s1"]
    literal = tmp_path / "run.yaml"
    literal.write_text('logger:\n  run_root: "${oc.env:HOME}/runs"\n')
    assert parse_config(Config, [f"config={literal}"]).logger.run_root == "${oc.env:HOME}/runs"


def test_report_asked_for_starts_its_baselines_lack_says_what_it_found():
    proc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "recipes" / "report.py"),
            "--starts",
            "2",
            "--out",
            "/nonexistent/x",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert proc.returncode == 2
    assert "played from --starts 2 starts (it has one for 20 starts)" in proc.stderr


def test_every_command_computes_on_one_thread_unless_told(monkeypatch):
    import torch

    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    torch.set_num_threads(2)
    try:
        cli.run_recipe(lambda argv: None, [])
        assert (os.environ["OMP_NUM_THREADS"], torch.get_num_threads()) == ("1", 1)
        monkeypatch.setenv("OMP_NUM_THREADS", "2")
        cli.run_recipe(lambda argv: None, [])
        assert torch.get_num_threads() == 2, "a thread count the user set is kept"
    finally:
        torch.set_num_threads(1)


@pytest.mark.parametrize(
    ("args", "said"),
    [
        (["--speeds", "0.35,0.35"], "--speeds='0.35,0.35' repeats a speed; accepted: each"),
        (["--data", "."], "argument --data: '.' is a directory; accepted: a file"),
        (["--family", "serpenoid", "--data", "."], "argument --data: '.' is a directory"),
        (["--speeds", ""], "--speeds=''; accepted: comma-separated speeds"),
        (["--family", "serpenoid", "--speeds", "nan"], "is for --family wave; accepted: --fam"),
        (["--trials", "50"], "--trials='50' is for --family serpenoid; accepted"),
    ],
)
def test_the_wave_frontier_refuses_a_search_it_could_not_keep(args, said):
    args = args if "--family" in args else ["--family", "wave", *args]
    proc = run_in_process("frontier.py", *args)
    assert proc.returncode == 2 and said in proc.stderr.strip().splitlines()[-1]


def as_a_shell_runs(args: list, timeout: float):
    """`args` run to its end as a shell starts a command: SIGINT at its default (an earlier
    test may have left this process ignoring it)."""
    return subprocess.run(
        args,
        capture_output=True,
        text=True,
        timeout=timeout,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


LOADING = """
from snake_trl.cli import quiet_start

quiet_start(__name__)
import time

print("loading", flush=True)
time.sleep(60)  # torch's imports, for as long as a test needs
"""


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGHUP])  # SIGHUP: the terminal closed
def test_ctrl_c_while_a_recipe_loads_is_one_line_and_exit_130(tmp_path, sig):
    script = tmp_path / "recipe.py"
    script.write_text(LOADING)
    proc = subprocess.Popen(
        [sys.executable, str(script)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(sig, signal.SIG_DFL),  # as a shell starts it
    )
    try:
        assert proc.stdout.readline().strip() == "loading"
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130 and err.strip() == "interrupted", err


@pytest.mark.parametrize(("name", "quiet"), [("snake-trl", True), ("mine.py", False)])
def test_the_command_is_quiet_from_the_package_s_first_import(tmp_path, name, quiet):
    """``import snake_trl`` loads numpy and gymnasium before any recipe's own `quiet_start`:
    the installed command (and a recipe run as a script) is quiet from there; a user's script
    keeps Python's Ctrl-C."""
    script = tmp_path / name
    script.write_text("import signal\nimport snake_trl\nprint(signal.getsignal(signal.SIGINT))\n")
    out = as_a_shell_runs([sys.executable, str(script)], timeout=120)
    assert ("_exit_at_start" in out.stdout) is quiet, out.stdout + out.stderr


def test_every_recipe_calls_quiet_start_before_its_other_imports():
    for path in sorted((ROOT / "recipes").glob("[!_]*.py")):
        body = ast.parse(path.read_text()).body[1:]  # after the docstring
        body = [s for s in body if not (isinstance(s, ast.ImportFrom) and s.module == "__future__")]
        first, call = ast.unparse(body[0]), ast.unparse(body[1])
        expected = ("from snake_trl.cli import quiet_start", "quiet_start(__name__)")
        assert (first, call) == expected, path.name


DESTRUCTOR = """
import os, signal, time
from snake_trl import cli

cli._signals_interrupt()


class Client:
    def __del__(self):  # as PyBullet's BulletClient disconnects
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(100_000):  # the handler runs here, inside the destructor
            pass


try:
    Client()
    time.sleep(30)
    print("the stop was lost")
except KeyboardInterrupt:
    print("stopped after the destructor")
"""


def test_a_stop_that_lands_in_a_destructor_comes_after_it_and_is_not_lost():
    out = as_a_shell_runs([sys.executable, "-c", DESTRUCTOR], timeout=60)
    assert out.stdout.strip() == "stopped after the destructor", out.stdout + out.stderr
    assert "Exception ignored" not in out.stderr, out.stderr


def test_the_installed_command_exits_quietly_on_a_signal_while_its_recipe_loads(monkeypatch):
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    monkeypatch.setattr(sys, "argv", ["snake-trl", "--version"])
    try:
        for sig in before:  # as a shell starts it: an earlier test may have left SIGINT ignored
            signal.signal(sig, signal.SIG_DFL)
        assert cli.main() == 0  # argv None: the installed command, before it imports a recipe
        assert signal.getsignal(signal.SIGTERM) is cli._exit_at_start
        assert signal.getsignal(signal.SIGINT) is cli._exit_at_start
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)
    cli.main(["--version"])  # called with its arguments (a test, a library): nothing changes
    assert signal.getsignal(signal.SIGTERM) is before[signal.SIGTERM]
    assert signal.getsignal(signal.SIGINT) is before[signal.SIGINT]


SECOND_SIGNAL = """
import os, signal, time
from snake_trl.cli import run_recipe


def main(argv):
    raise SystemExit(130)  # as a training recipe stops on a signal


try:
    run_recipe(main, [])
finally:
    os.kill(os.getpid(), signal.SIGINT)  # a second Ctrl-C while it exits
    time.sleep(0.5)
"""


def test_a_second_signal_while_a_stopped_command_exits_is_ignored(tmp_path):
    script = tmp_path / "recipe.py"  # a script: an interactive session keeps its Ctrl-C
    script.write_text(SECOND_SIGNAL)
    out = as_a_shell_runs([sys.executable, str(script)], timeout=60)
    assert out.returncode == 130 and "Traceback" not in out.stderr, out.stderr


def test_a_stop_signal_the_caller_ignores_stays_ignored_as_nohup_wants():
    from snake_trl.quiet import STOP_SIGNALS, quiet_start
    from snake_trl.train.signals import StopRequest

    before = {s: signal.getsignal(s) for s in STOP_SIGNALS}
    try:
        signal.signal(signal.SIGHUP, signal.SIG_IGN)
        quiet_start("__main__")
        stop = StopRequest()  # a training run's handler
        assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
        assert signal.getsignal(signal.SIGTERM) == stop._request
        stop.restore()
        signal.signal(signal.SIGHUP, signal.SIG_DFL)  # a terminal's: a hang-up stops the run
        stop = StopRequest()
        assert signal.getsignal(signal.SIGHUP) == stop._request
        stop.restore()
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)


def test_the_package_imports_and_the_command_runs_with_stdout_closed():
    """``>&-``: PyBullet's banner has nowhere to go, and is not silenced; nothing fails."""
    code = "import os; os.close(1); import snake_trl; os.write(2, b'imported')"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and proc.stderr.endswith("imported"), proc.stderr
