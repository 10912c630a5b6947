"""The code examples of the documentation run as written: every ```python block of docs/*.md
and of README.md (the README's user-loop block has its own test, tests/e2e/test_user_loop.py,
which compares it with forceqp.simulate). The blocks of one file run in order in one namespace
(a later block may use an earlier one's names, as a reader would), in a temporary folder; the
blocks assert what they show."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)
USER_LOOP = re.compile(r"<!-- user-loop -->\s*```python\n", re.S)


def blocks(path: Path) -> list[tuple[str, str]]:
    """(id, code) of each ```python block of ``path`` (the README's user-loop block left out)."""
    text = path.read_text(encoding="utf-8")
    skip = {m.end() for m in USER_LOOP.finditer(text)}
    out = []
    for m in BLOCK.finditer(text):
        if m.start(1) in skip:
            continue
        line = text.count("\n", 0, m.start()) + 1
        out.append((f"{path.relative_to(ROOT)}:{line}", m.group(1)))
    return out


DOCS = sorted((ROOT / "docs").glob("*.md"))
EXAMPLES = [b for p in [*DOCS, ROOT / "README.md"] for b in blocks(p)]


def test_the_docs_have_examples_in_every_guide():
    where = {i.split(":")[0] for i, _ in EXAMPLES}
    assert {"docs/getting-started.md", "docs/user-loop.md", "docs/benchmark.md", "README.md"} <= where


def test_the_extractor_skips_only_the_user_loop_block(tmp_path):
    doc = tmp_path / "x.md"
    doc.write_text("a\n```python\nx = 1\n```\n<!-- user-loop -->\n```python\ny = 2\n```\n```bash\nls\n```\n"
                   "```python\nz = 3\n```\n", encoding="utf-8")
    global ROOT
    old, ROOT = ROOT, tmp_path
    try:
        assert [c for _, c in blocks(doc)] == ["x = 1\n", "z = 3\n"]
    finally:
        ROOT = old


FILES = [p for p in [*DOCS, ROOT / "README.md"] if blocks(p)]


@pytest.mark.parametrize("path", FILES, ids=[str(p.relative_to(ROOT)) for p in FILES])
def test_examples_run_as_written(path, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    namespace: dict = {"__name__": "__docs_example__"}
    for name, code in blocks(path):
        exec(compile(code, name, "exec"), namespace)  # noqa: S102 - our own documentation
