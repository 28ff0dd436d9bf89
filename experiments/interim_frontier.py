"""The committed wave frontier with each point a running search has improved on replaced.

    python experiments/interim_frontier.py artifacts/wave/converged \\
        --out artifacts/deep_rl/ipop/wave_frontier.json

A converged search (``recipes/frontier.py --family wave``) takes hours a point; until it ends,
the studies measure against ``envs/wave_frontier.json``, whose points stopped early. This
writes that frontier with each point whose journal in the search folder (``search_nNN_vS.jsonl``,
the linear family) holds a feasible gait of lower search CoT replaced by that gait
(`snake_trl.studies.wave.journal_point`, marked not converged), for ``recipes/matched_speed.py
--wave-frontier``. Its ratios are against the best wave gaits known, not yet the converged ones.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from snake_trl.cli import parse_args, path_arg, run_recipe
from snake_trl.infra.files import write_json_atomic
from snake_trl.studies.wave import journal_point, wave_frontier_data

JOURNAL = re.compile(r"search_n(\d+)_v(\d+\.\d+)\.jsonl")


def interim(data: dict, folder: Path) -> list[str]:
    """Replace in `data` (a wave frontier) each point improved on by a journal in `folder`;
    returns what was replaced."""
    replaced = []
    for path in sorted(folder.glob("search_n*_v*.jsonl")):
        match = JOURNAL.fullmatch(path.name)
        if match is None:
            continue
        joints, speed = str(int(match[1])), match[2]
        point, old = journal_point(path, float(speed)), data.get(joints, {}).get(speed)
        if point is None or old is None:
            continue
        before, now = old["search"]["cost_of_transport"], point["search"]["cost_of_transport"]
        if now < before:
            data[joints][speed] = {**point, "num_joints": int(joints)}
            replaced.append(f"{joints} joints, {speed} m/s: search CoT {before:.4f} -> {now:.4f}")
    return replaced


def main(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("search", type=Path, help="a recipes/frontier.py --family wave --out")
    parser.add_argument("--out", type=path_arg, required=True, help="the frontier file written")
    args = parse_args(parser, argv)
    if not args.search.is_dir():
        parser.error(f"search {str(args.search)!r} is not a directory")
    data = wave_frontier_data()
    replaced = interim(data, args.search)
    if not replaced:
        parser.error(f"no journal in {str(args.search)!r} improves on a committed point")
    data["_made_by"] = "python experiments/interim_frontier.py " + " ".join(argv)
    data["_interim"] = replaced
    write_json_atomic(data, args.out)
    print("\n".join(replaced))


if __name__ == "__main__":
    sys.exit(run_recipe(main, sys.argv[1:]))
