"""The README's Python example runs as printed and gives a physical swim."""

import contextlib
import io
import re
from pathlib import Path

README = Path(__file__).resolve().parent.parent / "README.md"


def readme_python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_the_readme_example_runs_as_printed():
    (snippet,) = readme_python_blocks()
    assert len(snippet.strip().splitlines()) <= 10
    namespace: dict = {}
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(snippet, str(README), "exec"), namespace)  # noqa: S102 - the README's own code
    printed = out.getvalue()
    assert printed.startswith("v_bar ") and "COT" in printed
    m, t = namespace["m"], namespace["t"]
    assert m.reached and 0.05 < m.v_bar < 0.5 and m.p_avg > 0 and m.cot > 0
    assert namespace["phi"].shape == (len(t), 9) and namespace["x_cm"].shape == t.shape
    assert namespace["energy"][-1] > 0 and namespace["energy"][0] == 0.0
