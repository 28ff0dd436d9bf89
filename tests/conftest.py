import os
import subprocess
import sys
from pathlib import Path

# one thread per process, as the commands compute (`snake_trl.cli.run_recipe`): the tests' small
# networks gain nothing from a second thread, and on a busy machine threads that wait for a core
# make each call of a 64-unit layer take milliseconds; subprocesses inherit it
os.environ.setdefault("OMP_NUM_THREADS", "1")

import pytest  # noqa: E402
import torch  # noqa: E402

from snake_trl import SnakeEnv  # noqa: E402

torch.set_num_threads(int(os.environ["OMP_NUM_THREADS"]))


@pytest.fixture
def make_env():
    """Build SnakeEnvs that are closed after the test."""
    envs = []

    def make(*args, **kwargs):
        env = SnakeEnv(*args, **kwargs)
        envs.append(env)
        return env

    yield make
    for env in envs:
        if not env.is_closed:
            env.close()


def random_actions(env, steps, seed=0):
    """A fixed sequence of in-bounds actions, drawn from its own generator."""
    gen = torch.Generator().manual_seed(seed)
    low, high = env.action_spec.space.low, env.action_spec.space.high
    return [low + (high - low) * torch.rand(low.shape, generator=gen) for _ in range(steps)]


def play(env, actions):
    """Reset and step `env` through `actions`; returns the stacked step outputs."""
    td = env.reset()
    out = []
    for action in actions:
        td["action"] = action
        td = env.step(td)
        out.append(td["next"].clone())
        td = td["next"]
    return torch.stack(out)


ROOT = Path(__file__).resolve().parents[1]


def script_path(script) -> Path:
    """``recipes/<script>``, or the repository's own path where `script` names a folder
    (``experiments/policy_lag.py``)."""
    return ROOT / script if "/" in str(script) else ROOT / "recipes" / script


def run_script(script, *args, check=True):
    """Run ``recipes/<script>`` (or `script_path`'s other scripts) in a subprocess from the
    repository root."""
    proc = subprocess.run(
        [sys.executable, str(script_path(script)), *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
    )
    if check and proc.returncode != 0:
        raise AssertionError(f"{script} failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    return proc


def run_in_process(script, *args):
    """``recipes/<script>``'s ``main`` the way the command runs it (`snake_trl.cli.run_recipe`),
    in this process, from the repository root: its exit code and output, without a
    subprocess's start of torch and TorchRL. For the one-line errors; each command keeps one
    subprocess test of its own."""
    import contextlib
    import importlib.util
    import io
    import os
    import types

    from snake_trl.cli import run_recipe

    name = f"_recipe_{Path(script).stem}"
    module = sys.modules.get(name)
    if module is None:
        spec = importlib.util.spec_from_file_location(name, script_path(script))
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # before it runs: its dataclasses look their module up
        spec.loader.exec_module(module)
    out, err, here = io.StringIO(), io.StringIO(), os.getcwd()
    os.chdir(ROOT)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = run_recipe(module.main, list(args))
            except SystemExit as exit_:
                code = exit_.code if isinstance(exit_.code, int) else 1
    finally:
        os.chdir(here)
    return types.SimpleNamespace(returncode=code, stdout=out.getvalue(), stderr=err.getvalue())


def merged(*args: str) -> list[str]:
    """``key=value`` arguments with each key once, a later one replacing an earlier one in its
    place (a recipe refuses a key given twice)."""
    by_key = {}
    for arg in args:
        by_key[arg.split("=", 1)[0]] = arg
    return list(by_key.values())
