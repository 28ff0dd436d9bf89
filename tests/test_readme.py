import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


@pytest.mark.slow
def test_readme_python_snippets_run(capsys):
    example, replay = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    namespace = {}
    exec(compile(example, str(README), "exec"), namespace)
    namespace["batched"].close(raise_if_closed=False)
    assert namespace["rollout"]["next", "joint_abs_power"].shape == (100, 17)
    assert namespace["metrics"]["reached"], "the hand-tuned paper gait reaches the target"
    printed = capsys.readouterr().out.splitlines()
    assert printed[0] == "torch.Size([100, 17])" and " s, CoT 0." in printed[1], printed
    namespace = {}
    exec(compile(replay, str(README), "exec"), namespace)
    assert namespace["metrics"]["reached"], "the committed gait reaches from a held-out start"


def test_every_guarantee_names_tests_that_exist():
    text = (README.parent / "RELIABILITY.md").read_text()
    rows = [line for line in text.splitlines() if line.startswith("| ") and "`tests/" in line]
    assert len(rows) >= 15
    for row in rows:
        module = None
        for ref in re.findall(r"`([^`]*::[^`]+)`", row):
            path, _, name = ref.rpartition("::")
            module = path or module  # "::name" continues the last file named in the row
            source = (README.parent / module).read_text()
            assert re.search(rf"^def {re.escape(name)}\(", source, flags=re.M), ref


def test_the_readme_quotes_the_committed_results():
    """Every number of the README's results section is read from the artifacts here."""
    import json

    from snake_trl.studies.frontier import frontier_cot, load_near_frontier
    from snake_trl.studies.records import baseline_episodes, rescored_front
    from snake_trl.studies.stats import fmt_ci

    text = README.read_text()
    results = text[text.index("## Results") : text.index("## Use it")]
    matched = json.loads((README.parent / "artifacts/wave_learning/summary.json").read_text())
    residual = matched["configurations"]["residual_v035/ppo_snake__energy_residual_v035"]
    hand, held_out = residual["selection"]["hand"], residual["held_out"]
    searched = load_near_frontier(17)
    front = rescored_front(baseline_episodes(README.parent / "artifacts/baselines/gaits", 20))
    seeds = json.loads((README.parent / "artifacts/report/held_out.json").read_text())
    quoted = [
        f"{hand['time_to_target_s']:.2f} s",
        fmt_ci(seeds["PPO"]["time_to_target_s"], 2),
        fmt_ci(seeds["PPO"]["mean_abs_power_w"], 1),
        *(fmt_ci(seeds["PPO"][k], 3) for k in ("time_ratio", "power_ratio")),
        *(fmt_ci(seeds[a]["cot_ratio_serpenoid"], 2) for a in ("PPO", "TRPO")),
        *(fmt_ci(held_out[k], 2) for k in ("time_to_target_s", "mean_abs_power_w")),
        *(fmt_ci(held_out[k], 3) for k in ("time_ratio", "power_ratio", "cot_ratio_serpenoid")),
        *(f"{frontier_cot(v, front):.3f}" for v in (0.30, 0.35, 0.50)),
        f"keep {len(front)} of its {len(searched)} gaits",
    ]
    deep = json.loads((README.parent / "artifacts/deep_rl/residual/summary.json").read_text())
    for name in ("pink", "es_plus_net_kept"):
        held = deep["configurations"][f"{name}/ppo_snake__wave_residual_v035"]["held_out"]
        quoted.append(fmt_ci(held["cot_ratio_wave"], 3))
    quoted.append(fmt_ci(held["over_start"], 3))
    flowed = " ".join(results.split())  # a number may wrap at the line's end
    for number in quoted:
        assert number in flowed, number


def test_the_readme_quotes_the_committed_report(monkeypatch):
    """The README's seed-study numbers are the report's, recomputed from the committed runs."""
    import json

    from snake_trl.infra.files import cached_json
    from snake_trl.sim.config import SnakeConfig
    from snake_trl.studies import matched
    from snake_trl.studies.paper import PAPER_JOINTS
    from snake_trl.studies.records import load_study, values
    from snake_trl.studies.stats import mean_ci
    from snake_trl.studies.tables import results_table

    art = README.parent / "artifacts"
    modes = art / "studies" / "action_modes"
    study = load_study(
        art / "studies" / "paper_seeds",
        art / "baselines",
        art / "report" / "scores",
        20,
        modes=modes if modes.is_dir() else None,
    )
    text = README.read_text()
    assert results_table(study) in text, "the results table is stale: python recipes/report.py"
    results = " ".join(text[text.index("## Results") : text.index("## Use it")].split())
    ppo = study.records["PPO"]
    hand = mean_ci(values(study.hand["episodes"], "time_to_target_s"))
    quoted = [
        f"Over {len(ppo)} seeds",
        f"{hand['mean']:.2f} s",
        f"omega {study.hand['omega']:.2f}",
        f"{PAPER_JOINTS} joints",
    ]

    # the held-out numbers the README quotes (test_the_readme_quotes_the_committed_results)
    # are those the committed episodes give
    def committed(path, key, compute):  # the committed caches, never a new episode
        return cached_json(path, key, lambda: pytest.fail(f"{path} is not committed"), "episodes")

    monkeypatch.setattr("snake_trl.studies.scores.cached_episodes", committed)
    paper = SnakeConfig.from_preset("paper")
    scores = art / "report/scores"
    held_out = matched.held_out_check(study.runs, study.hand, study.front, paper, scores)
    assert json.loads(json.dumps(held_out)) == json.loads(
        (art / "report/held_out.json").read_text()
    )
    for number in quoted:
        assert number in results, number
