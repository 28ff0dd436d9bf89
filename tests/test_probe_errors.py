"""Bad input to the commands that do not train: one line and exit 2 (or 1 for a file), never
a traceback; Ctrl-C stops a command and its workers at once."""

import json
import signal
import subprocess
import sys
import time

import pytest
from conftest import ROOT, run_in_process


@pytest.mark.parametrize(
    ("script", "args", "message"),
    [
        ("serpenoid.py", ["--seed", "-1"], "seed=-1 is out of range; accepted:"),
        ("serpenoid.py", ["--omega-sweep", "0", "1000", "1e-6"], "accepted: at most 10000"),
        ("baselines.py", ["--pick-omegas", "0.1:1000:1e-9"], "accepted: at most 10000"),
        ("baselines.py", ["--joints", "5-1"], "--joints: '5-1' is out of range; accepted:"),
        ("plot_curves.py", ["runs/x", "--bins", "-5"], "--bins -5 is out of range; accepted:"),
        ("sweep.py", ["--out", "o", "--ray-address", "notaport"], "accepted: auto, host:port"),
    ],
)
def test_bad_input_is_one_line_with_exit_2(script, args, message):
    proc = run_in_process(script, *args)
    assert proc.returncode == 2, proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("error:") or ": error:" in last, last  # ours, or argparse's
    assert message in proc.stderr and "Traceback" not in proc.stderr


def test_an_out_that_is_a_file_is_one_line_with_exit_1(tmp_path):
    (tmp_path / "afile").write_text("")
    proc = run_in_process("serpenoid.py", "--out", str(tmp_path / "afile"))
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith("error: ")


def test_a_config_value_of_the_wrong_shape_names_its_source(tmp_path):
    from snake_trl.recipes.ppo_snake import Config

    from snake_trl.sim.checks import ConfigError
    from snake_trl.train.config import parse_config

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


SLOW_POOL = """
import sys, time

from snake_trl.cli import run_recipe
from snake_trl.infra.pool import process_pool

def work(_):
    time.sleep(600)

def main(argv):
    with process_pool(2) as pool:
        print("started", flush=True)
        list(pool.map(work, range(2)))

if __name__ == "__main__":
    sys.exit(run_recipe(main, []))
"""


def test_ctrl_c_stops_a_command_and_its_pool_workers_within_seconds(tmp_path):
    script = tmp_path / "slow.py"
    script.write_text(SLOW_POOL)
    proc = subprocess.Popen(
        [sys.executable, str(script)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    try:
        assert proc.stdout.readline().strip() == b"started"
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)  # to the main process only, as `kill -INT` does
        sent = time.monotonic()
        _, err = proc.communicate(timeout=30)
        assert time.monotonic() - sent < 10
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130 and b"Traceback" not in err and b"interrupted" in err
