"""The paper's reported results, once, as data: by the label of the gait they describe."""

PAPER_RESULTS = {
    "PPO": {"time_to_target_s": 28.2, "speed_mps": 0.35, "mean_power_w": 0.152},
    "TRPO": {"time_to_target_s": 26.0, "mean_power_w": 0.201},
    "serpenoid": {"time_to_target_s": 33.0, "speed_mps": 0.30, "mean_power_w": 0.247},
}
"""Time to target (s), speed (m/s) and mean signed power (W) of the learned gaits and the
equation controller on the paper's 17-joint snake (its Table VI and text)."""

PAPER_SPEEDUP = 0.075
"""The paper's text: PPO's gait is 7.5% faster than the equation controller's (its own 0.35 vs
0.30 m/s would be 16.7%, and 28.2 vs 33 s 17.0%)."""

HEADLINE_TIME = (
    PAPER_RESULTS["PPO"]["time_to_target_s"] / PAPER_RESULTS["serpenoid"]["time_to_target_s"]
)
HEADLINE_POWER = PAPER_RESULTS["PPO"]["mean_power_w"] / PAPER_RESULTS["serpenoid"]["mean_power_w"]
"""The paper's headline as bounds on a learned gait against the hand-tuned one on the same
starts, the one home of the bounds every study tests: at most 0.855x its time to target
(28.2 / 33 s) and 0.615x its power (0.152 / 0.247 W, the paper's signed power; the studies apply
it to absolute power and say so)."""


ALGOS = ("PPO", "TRPO")
"""The labels of the algorithms the paper compares (their recipes declare them)."""


PAPER_JOINTS = 17


PLANNED_SEEDS = 3
"""Seeds per joint count and per action mode in the sweeps' commands (``--seeds 0-2``)."""


PLANNED_JOINTS = tuple(range(5, 19))


PLANNED_MODES = ("omega", "serpenoid", "joints", "smooth_serpenoid", "residual", "smooth_residual")
