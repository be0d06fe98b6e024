"""The resolved-rate control example of docs/actuation.md, run as written."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_resolved_rate_example_reaches_its_target(capsys):
    text = (ROOT / "docs" / "actuation.md").read_text()
    section = text.split("## Example: resolved-rate control", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    exec(compile(code, "docs/actuation.md", "exec"), {})  # asserts the final error itself
    assert "remaining error" in capsys.readouterr().out
