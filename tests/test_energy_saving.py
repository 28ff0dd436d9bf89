import json
import math

import pytest
from conftest import run_in_process, run_script

from snake_trl.studies import energy as energy_saving
from snake_trl.studies.frontier import frontier_cot, load_frontier

HAND = {"time_to_target_s": 32.0, "mean_abs_power_w": 10.0}
FRONT = load_frontier(17)
GAIT = {"amplitude": 0.2, "omega": 0.48, "phase_offset": 0.4}


def summary(time, power, speed=0.4, cot=0.08, reach=1.0):
    return {
        "reach_rate": reach,
        "time_to_target_s": time,
        "speed_mps": speed,
        "mean_abs_power_w": power,
        "mean_power_w": power / 3,
        "cost_of_transport": cot,
    }


@pytest.mark.parametrize(
    "time, power, reach, meets",
    [
        (27.3, 6.1, 1.0, True),  # 0.853x and 0.61x
        (27.5, 6.1, 1.0, False),  # 0.859x the time
        (27.3, 6.2, 1.0, False),  # 0.62x the power is above 0.152 / 0.247
        (27.3, 6.1, 0.9, False),  # one start missed
    ],
)
def test_a_seed_meets_the_bounds_only_within_both_on_every_start(
    time, power, reach, meets, tmp_path
):
    row = energy_saving.seed_row("c", tmp_path, summary(time, power, reach=reach), HAND, FRONT)
    assert row["meets_bounds"] is meets
    assert row["time_ratio"] == pytest.approx(time / 32.0)
    assert row["cot_ratio"] == pytest.approx(0.08 / frontier_cot(0.4, FRONT))


def test_the_table_puts_a_configuration_at_a_speed_only_within_the_speed_tolerance(tmp_path):
    def config(speeds, cot):
        rows = [
            energy_saving.seed_row("c", tmp_path, summary(25, 6, speed=v, cot=cot), HAND, FRONT)
            for v in speeds
        ]
        return energy_saving.config_summary(rows)

    text = energy_saving.table(
        {**HAND, "speed_mps": 0.3, "cost_of_transport": 0.19, **GAIT},
        {"c": config((0.35, 0.36), 0.07), "d": config((0.364, 0.364), 0.06)},  # d: 4% fast
        FRONT,
        10,
    )
    assert text.startswith("Hand-tuned serpenoid (A 0.2, omega 0.48, phi 0.4) over the same 10")
    at = {line.split("|")[1].strip(): line for line in text.splitlines() if line.startswith("| 0.")}
    assert "| c |" in at["0.35"] and "none within 3%" in at["0.30"] and "none" in at["0.50"]


def _hand_gait(folder, starts):
    """A hand-tuned gait as recipes/baselines.py writes it: 33 s and 10 W from every start."""
    episodes = [summary(33.0, 10.0, speed=10 / 33, cot=0.19) | {"reached": True}] * starts
    data = {"kind": "hand", "num_joints": 17, **GAIT, "starts": starts, "reset_noise": 0.05}
    data["episodes"] = episodes
    folder.mkdir(parents=True)
    (folder / "hand__n17.json").write_text(json.dumps(data))


@pytest.mark.slow
def test_the_recipe_scores_every_seed_and_reuses_unchanged_scores(tmp_path):
    sweep = tmp_path / "sweep"
    for seed in (0, 1):
        run_script(
            "ppo_snake.py",
            "env.preset=energy_residual",
            "env.overrides.num_joints=5",
            "env.overrides.max_episode_steps=20",
            "env.num_workers=1",
            "env.num_envs=4",
            "collector.frames_per_batch=64",
            "collector.total_frames=64",
            "loss.epochs=1",
            "loss.mini_batch_size=64",
            "logger.progress_bar=false",
            f"seed={seed}",
            f"logger.run_dir={sweep / f'ppo_snake__energy_residual__s{seed}'}",
        )
    out, baselines = tmp_path / "out", tmp_path / "baselines"
    args = (str(sweep), "--out", str(out), "--starts", "2", "--baselines", str(baselines))
    assert "is not a directory" in run_in_process("energy_saving.py", *args).stderr
    baselines.mkdir()
    proc = run_in_process("energy_saving.py", *args)
    assert proc.returncode == 2 and "no 17-joint hand-tuned gait played from 2 starts" in (
        proc.stderr
    )
    assert not out.exists(), "a refused study leaves no empty --out behind"
    _hand_gait(baselines / "gaits", starts=2)
    assert run_in_process("energy_saving.py", *args).returncode == 0
    data = json.loads((out / "summary.json").read_text())
    assert data["hand_tuned"]["omega"] == 0.48 and data["frontier"] == "searched"
    assert data["hand_tuned"]["time_to_target_s"] == pytest.approx(33.0)
    assert [r["run"] for r in data["seeds"]] == [
        f"ppo_snake__energy_residual__s{k}" for k in (0, 1)
    ]
    config = data["configurations"]["sweep/ppo_snake__energy_residual"]
    assert config["seeds"] == 2 and config["seeds_meeting_bounds"] == 0  # 20 steps reach nothing
    assert math.isnan(config["time_to_target_s"]["mean"])
    assert len((out / "scores.csv").read_text().splitlines()) == 1 + 2 * 2
    for name in ("table.md", "frontier_comparison.png", "learning_curves.png"):
        assert (out / name).stat().st_size > 0, name
    cached = sorted((out / "scores").iterdir())
    stamps = [p.stat().st_mtime_ns for p in cached]
    assert run_in_process("energy_saving.py", *args).returncode == 0
    assert [p.stat().st_mtime_ns for p in cached] == stamps, "unchanged runs are not re-played"


def test_the_best_gait_comes_from_the_configuration_with_most_seeds_within_the_bounds(tmp_path):
    def rows(config, cots, meets):
        out = []
        for k, (cot, ok) in enumerate(zip(cots, meets, strict=True)):
            row = energy_saving.seed_row(
                config, tmp_path / f"r__s{k}", summary(25, 6, cot=cot), HAND, FRONT
            )
            out.append({**row, "meets_bounds": ok})
        return out

    a = rows("a", [0.05, 0.06, 0.07], [True, False, False])  # cheapest, but 1 seed within
    b = rows("b", [0.09, 0.08, 0.10], [True, True, False])
    summaries = {"a": energy_saving.config_summary(a), "b": energy_saving.config_summary(b)}
    best = energy_saving.pick_best(a + b, summaries)
    assert (best["configuration"], best["run"]) == ("b", "r__s1")
    none = [{**r, "meets_bounds": False} for r in a]
    assert energy_saving.pick_best(none, {"a": energy_saving.config_summary(none)}) is None
