"""Every TOML snippet of the README and docs/ is a scenario (or a part of one) that validates,
builds and survives ``show`` (resolve, write as TOML, read back, the same document); the Python
that docs/architecture.md writes a term and a friction model with is the plugin its snippet names."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
#: blocks that are not scenario files (a package's pyproject.toml)
NOT_SCENARIOS = ("[project.entry-points",)


def _blocks(lang: str):
    for path in DOCS:
        for k, m in enumerate(re.finditer(rf"```{lang}\n(.*?)```", path.read_text(encoding="utf-8"), re.S)):
            yield path, k, m.group(1)


SNIPPETS = [(f"{p.relative_to(ROOT)}#{k}", text) for p, k, text in _blocks("toml")
            if not any(text.lstrip().startswith(s) for s in NOT_SCENARIOS)]


def _plugin_from_architecture(folder: Path) -> None:
    """``mine.py``: the Python blocks of docs/architecture.md that define the term and the friction
    model, as a user would paste them."""
    text = "\n".join(code for path, _, code in _blocks("python") if path.name == "architecture.md")
    (folder / "mine.py").write_text(text)


def test_there_are_snippets_to_check():
    assert len(SNIPPETS) >= 4, [name for name, _ in SNIPPETS]


@pytest.mark.parametrize("name, text", SNIPPETS, ids=[n for n, _ in SNIPPETS])
def test_a_documented_snippet_validates_builds_and_round_trips(name, text, tmp_path):
    from dualadapt.config import dumps, load_document, load_scenario

    snippet = tomllib.loads(text)
    if "robot" in snippet and "initial" in snippet:
        doc = snippet
    else:  # a part of a scenario: put into the paper's
        doc, _ = load_document("paper")
        doc.update(snippet)
    if "plugins" in doc:
        _plugin_from_architecture(tmp_path)
    path = tmp_path / "snippet.toml"
    path.write_text(dumps(doc))
    sc, resolved = load_scenario(str(path))
    assert sc.controllers, name
    again = tmp_path / "again.toml"
    again.write_text(dumps(resolved))
    _, resolved_again = load_scenario(str(again))
    assert resolved_again == resolved, name
