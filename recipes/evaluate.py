"""Evaluate a trained checkpoint against the env's own equation gait on the same starts.

    python recipes/evaluate.py artifacts/ppo_paper/best.pt --out artifacts/ppo_paper

The equation gait is the env's config gait: the hand-tuned serpenoid of the paper's presets
("serpenoid"), or the travelling wave a residual preset plays ("wave").

Writes to --out: ``comparison.json`` (per-episode metrics and summaries of both gaits, beside
the paper's numbers), ``trajectories.png`` (joint angles over time, learned vs equation, as in
the paper's Figs. 4-5, plus the action), ``shape.png`` (each gait's amplitude and lag along the
body) and one video of each gait's first episode: a GIF by default, an mp4 with ``--video mp4``
(imageio's ffmpeg plugin, ``pip install "snake-trl[video]"``), none with ``--video none``.
``--log-video`` also logs each video to the logger of the checkpoint's run, at its frame count:
the same W&B run, and a TensorBoard log or torchrl's CSV video file in the run's ``logs/``
(under --out for a checkpoint copied without its run's logs).
"""

from __future__ import annotations

from snake_trl.cli import quiet_start

quiet_start(__name__)  # a Ctrl-C while torch loads: "interrupted", exit 130, no traceback

import argparse
import sys
from pathlib import Path

import imageio.v2 as imageio
import numpy as np

from snake_trl.cli import dir_arg, parse_args, path_arg, run_recipe
from snake_trl.errors import ConfigError
from snake_trl.infra.files import file_name, write_atomic, write_bytes_atomic, write_json_atomic
from snake_trl.sim.actions import ACTION_MODES
from snake_trl.sim.metrics import rollout_metrics, rollouts, summarize
from snake_trl.studies.paper import PAPER_RESULTS
from snake_trl.studies.plots import gait_shape_figure, trajectories
from snake_trl.train.config import MAX_EPISODES

VIDEO_FORMATS = ("gif", "mp4", "none")


def write_video(path: Path, frames: list, seconds_per_frame: float) -> None:
    """`frames` as a GIF or an mp4 (by `path`'s suffix), written atomically."""
    if path.suffix == ".gif":  # made in memory: a full disk is then an OSError naming path
        gif = {"format": "GIF", "duration": seconds_per_frame * 1000, "loop": 0}
        write_bytes_atomic(imageio.mimwrite("<bytes>", frames, **gif), path)
        return
    kwargs = {"format": "FFMPEG", "fps": 1 / seconds_per_frame, "macro_block_size": 8}
    write_atomic(path, lambda tmp: imageio.mimsave(tmp, frames, **kwargs))


def check_mp4_writer() -> None:
    """A one-line error, before any episode runs, if imageio cannot write mp4 here."""
    try:
        import imageio_ffmpeg  # noqa: F401 (the plugin imageio's FFMPEG format needs)
    except ImportError:
        raise ConfigError(
            "--video mp4 needs imageio's ffmpeg plugin; install it with "
            'pip install "snake-trl[video]" (or imageio-ffmpeg), or use --video gif'
        ) from None


def run_gait(env, policy, episodes: int, seed: int, video: Path | None, frame_every: int):
    """Deterministic episodes of `policy` from the starts ``seed, seed + 1, ...`` (episode k
    meets ``SnakeEnv(seed=seed + k)``'s first reset, whatever gait played before): (per-episode
    metrics, the first episode's rollout, its frames). The first episode is rendered to `video`
    (a GIF or an mp4), one frame every `frame_every` steps."""
    frames, steps = [], [0]

    def grab(env_, _td):  # every `frame_every` env steps (each action_repeat control steps)
        if steps[0] % frame_every == 0:
            frames.append(env_.render())
        steps[0] += 1

    results, first = [], None
    for k in range(episodes):
        env.set_seed(seed + k)
        callback = grab if video is not None and k == 0 else None
        (td,) = rollouts(env, policy, 1, callback=callback)
        if callback is not None:  # the end pose: the rollout's callback skips the last step
            frames.append(env.render())
        results.append(rollout_metrics(env, td))
        first = td if first is None else first
    if video is not None:
        write_video(video, frames, frame_every * env.config.step_dt)
    return results, first, frames


def log_video(logger, name: str, frames: list, step: int, fps: float) -> None:
    """`frames` (H x W x 3 images) as one video in a torchrl logger."""
    import torch

    video = torch.from_numpy(np.stack(frames)).permute(0, 3, 1, 2).unsqueeze(0)  # N T C H W
    logger.log_video(f"eval/{name}", video, step=step, fps=max(1, round(fps)))


def main(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", type=path_arg)
    parser.add_argument("--out", type=dir_arg, help="default: the checkpoint's directory")
    parser.add_argument(
        "--episodes",
        type=int,
        default=1,
        help="episodes per gait, from the starts --seed, --seed + 1, ... (differ with reset noise)",
    )
    parser.add_argument(
        "--reset-noise",
        type=float,
        default=0.0,
        help="initial joint-angle noise in rad (0: the paper's fixed pose)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--frame-every", type=int, help="steps between frames (default 6 or fewer)")
    parser.add_argument(
        "--video", choices=VIDEO_FORMATS, help="each gait's first episode as (default: gif)"
    )
    parser.add_argument("--no-gif", action="store_true", help="the same as --video none")
    parser.add_argument(
        "--log-video",
        action="store_true",
        help="also log each video to the logger of the checkpoint's training run (beside its "
        "logs, or under --out for a checkpoint copied alone)",
    )
    args = parse_args(parser, argv)
    if not 1 <= args.episodes <= MAX_EPISODES:
        parser.error(f"--episodes {args.episodes} is out of range; accepted: 1-{MAX_EPISODES}")
    if not 0 <= args.seed <= 2**64 - args.episodes:  # the starts --seed .. --seed+episodes-1
        parser.error(
            f"--seed {args.seed} is out of range for --episodes {args.episodes}; accepted: "
            f"0 to 2**64 - {args.episodes} (the starts are --seed to --seed + episodes - 1)"
        )
    if args.frame_every is not None and args.frame_every < 1:
        parser.error(f"--frame-every {args.frame_every} is out of range; accepted: >= 1")
    if args.no_gif and args.video not in (None, "none"):
        parser.error(f"--no-gif and --video {args.video} disagree; accepted: one of them")
    video = "none" if args.no_gif else args.video or "gif"
    if video == "mp4":
        check_mp4_writer()
    if args.log_video and video == "none":
        parser.error("--log-video needs a video; drop --video none (or --no-gif)")

    args.out = args.checkpoint.parent if args.out is None else args.out
    # torch and TorchRL load here, once the arguments are known to be good
    from snake_trl.sim.serpenoid import serpenoid_policy
    from snake_trl.train.checkpoints import load_checkpoint, load_env, load_policy, run_label
    from snake_trl.train.run import run_logger

    policy = load_policy(args.checkpoint)
    ckpt = load_checkpoint(args.checkpoint)
    label = run_label(ckpt)
    logger = run_logger(args.checkpoint, args.out) if args.log_video else None
    gaits = {label: policy}
    env = load_env(args.checkpoint, reset_noise=args.reset_noise, seed=args.seed)
    steps = -(-env.max_episode_steps // env.config.action_repeat)  # an episode's env steps
    args.frame_every = min(6, steps) if args.frame_every is None else args.frame_every
    if args.frame_every > steps:
        parser.error(
            f"--frame-every {args.frame_every} is out of range; accepted: 1-{steps}, the steps "
            "of an episode"
        )
    # the env's own equation gait: a travelling wave where its config gives the wave a shape
    shaped = any(env.config.amplitude_shape) or any(env.config.phase_shape)
    equation = "wave" if shaped else "serpenoid"
    if label.lower() in (equation, "checkpoint", "reset_noise"):  # comparison.json's own keys
        gaits = {f"{label} (learned)": policy}
    gaits[equation] = serpenoid_policy(env)
    args.out.mkdir(parents=True, exist_ok=True)

    result, runs = {"checkpoint": str(args.checkpoint), "reset_noise": args.reset_noise}, {}
    for name, gait in gaits.items():  # both gaits meet the same starts
        path = None if video == "none" else args.out / f"{file_name(name.lower())}.{video}"
        episodes, runs[name], frames = run_gait(
            env, gait, args.episodes, args.seed, path, args.frame_every
        )
        if logger is not None:
            fps = 1 / (args.frame_every * env.config.step_dt)
            log_video(logger, name.lower(), frames, ckpt.get("frames", 0), fps)
        paper = PAPER_RESULTS.get(name, {})
        result[name] = {"summary": summarize(episodes), "episodes": episodes, "paper": paper}
    env.close()
    if logger is not None:
        logger.close()

    write_json_atomic(result, args.out / "comparison.json")
    action_label = ACTION_MODES[env.action_mode].label
    trajectories(runs, args.out / "trajectories.png", label, action_label)
    gait_shape_figure(runs, args.out / "shape.png", f"{label} vs the {equation} gait")
    for name in gaits:
        s = result[name]["summary"]
        print(
            f"{name:>10}: reach {s['reach_rate']:.2f}, {s['time_to_target_s']:.2f} s, "
            f"{s['speed_mps']:.3f} m/s, signed {s['mean_power_w']:.2f} W, "
            f"absolute {s['mean_abs_power_w']:.2f} W, CoT {s['cost_of_transport']:.3f}"
        )


if __name__ == "__main__":
    sys.exit(run_recipe(main, sys.argv[1:]))
