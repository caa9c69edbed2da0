"""The README and docs: the Python example runs as printed, two commands, no history in the manual."""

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


DOCS = [README, *sorted((README.parent / "docs").glob("*.md"))]
# What a lab notebook says and a manual does not: numbered rounds of work, evenings, commit hashes,
# diaries of attempts. git keeps the history. (The figures table's one date, when it was measured, is
# the exception the README needs.)
HISTORY = [
    (r"\bsession \d+", "a numbered session"),
    (r"\b(this|that|last|yesterday) (evening|morning|afternoon|session|night)\b", "a time of day or a session"),
    (r"\byesterday\b|\blast week\b|\btoday\b", "a date"),
    (r"\btried,? (and )?not kept\b|\bwas tried\b|\bnot kept\b|\btried and dropped\b", "a diary of attempts"),
    (r"\bold names?\b", "names from before a release"),
    (r"\bwe had\b|\bwe tried\b", "a diary"),
    (r"\b(?=[0-9a-f]*\d)(?=[0-9a-f]*[a-f])[0-9a-f]{7,40}\b", "a commit hash"),
]


def history_in(text: str) -> list[str]:
    found = []
    for number, line in enumerate(text.splitlines(), 1):
        for pattern, what in HISTORY:
            match = re.search(pattern, line, flags=re.I)
            if match:
                found.append(f"line {number}: {what}: {match.group(0)!r}")
    return found


def test_readme_and_docs_say_what_is_not_what_was():
    found = {str(p.relative_to(README.parent)): history_in(p.read_text()) for p in DOCS}
    assert not {k: v for k, v in found.items() if v}, found


def test_the_history_check_finds_history():
    assert history_in("Measured in session 9, 06d323f, tried, not kept.") == [
        "line 1: a numbered session: 'session 9'", "line 1: a diary of attempts: 'tried, not kept'",
        "line 1: a commit hash: '06d323f'"]
    assert history_in("The default is 5 deg; the RIHS01 hash is checked; cafe and 1234567 are words.") == []


def test_the_readme_has_exactly_two_commands():
    text = README.read_text()
    section = text.split("## The two commands", 1)[1].split("\n## ", 1)[0]
    commands = [line.strip() for line in section.splitlines() if line.startswith("    ")]
    assert commands == ["bash scripts/main.sh", "bash scripts/test.sh"]
    ci = (README.parent / ".ci" / "run").read_text()
    assert "bash scripts/test.sh" in ci


def module_table(text: str) -> dict[str, set[str]]:
    """docs/architecture.md's folder -> modules table."""
    rows = re.findall(r"^\| `([a-z_/]+)/` \| ([a-z_, ]+) \|$", text, flags=re.M)
    return {folder: {m.strip() for m in modules.split(",")} for folder, modules in rows}


def test_the_architecture_doc_lists_every_module_by_its_folder():
    root = Path(__file__).resolve().parents[1]
    tree = {}
    for package in ("snake_sim", "snake_control", "snake_energy"):
        for folder in sorted({p.parent for p in (root / package).rglob("*.py")}):
            modules = {p.stem for p in folder.glob("*.py")} - {"__init__", "__main__"}
            tree[folder.relative_to(root).as_posix()] = modules
    assert module_table((root / "docs" / "architecture.md").read_text()) == tree


def test_the_module_table_check_sees_a_missing_module():
    table = module_table("| folder | modules |\n| --- | --- |\n| `snake_sim/engine/` | bus, plant |\n")
    assert table == {"snake_sim/engine": {"bus", "plant"}}
