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
