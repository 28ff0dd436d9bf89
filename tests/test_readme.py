import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


@pytest.mark.slow
def test_readme_python_snippet_runs():
    (block,) = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    namespace = {}
    exec(compile(block, str(README), "exec"), namespace)
    namespace["batched"].close(raise_if_closed=False)
    assert namespace["rollout"]["next", "joint_abs_power"].shape == (100, 17)
    assert namespace["metrics"][0]["reached"], "the hand-tuned paper gait reaches the target"
