import subprocess
import sys
from pathlib import Path

import pytest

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
    assert len(light) > 10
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


def test_a_recipe_reads_its_flags_from_a_config_file(tmp_path):
    from conftest import run_in_process

    config = tmp_path / "frontier.yaml"
    config.write_text("joints: '17'\ntrials: 0\n")
    proc = run_in_process("frontier.py", f"config={config}")
    assert proc.returncode == 2 and "--trials=0" in proc.stderr.strip().splitlines()[-1]
