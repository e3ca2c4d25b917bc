"""Every TOML snippet of the README and docs/ is a scenario (or a part of one) that validates,
builds and survives ``show`` (resolve, write as TOML, read back, the same document); the Python
that docs/architecture.md writes a term and a friction model with is the plugin its snippet names."""

from __future__ import annotations

import os
import re
import subprocess
import sys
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


_CHECK = """
import sys
from dualadapt.config import dumps, load_scenario
sc, resolved = load_scenario(sys.argv[1])
assert sc.controllers
with open(sys.argv[2], "w") as f:
    f.write(dumps(resolved))
_, again = load_scenario(sys.argv[2])
assert again == resolved, (again, resolved)
print("ok")
"""


@pytest.mark.parametrize("name, text", SNIPPETS, ids=[n for n, _ in SNIPPETS])
def test_a_documented_snippet_validates_builds_and_round_trips(name, text, tmp_path):
    from dualadapt.config import dumps, load_document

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
    # (a fresh process: its plugin registers the docs' kinds, which the test suite's own may hold)
    r = subprocess.run([sys.executable, "-c", _CHECK, str(path), str(tmp_path / "again.toml")], capture_output=True,
                       text=True, timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT / "src")})
    assert r.returncode == 0 and r.stdout.strip() == "ok", (name, r.stderr[-3000:])


def _docstring_layout() -> str:
    """The scenario layout that :mod:`dualadapt.config.schema`'s docstring writes out (its
    literal block), as TOML."""
    import textwrap

    import dualadapt.config.schema as schema

    block = schema.__doc__.split("::\n", 1)[1]
    lines = []
    for line in block.splitlines():
        if line.strip() and not line.startswith("    "):
            break  # (the end of the literal block)
        lines.append(line)
    return textwrap.dedent("\n".join(lines))


def test_the_schema_docstring_s_layout_is_a_scenario_that_builds_and_round_trips(tmp_path):
    from dualadapt.config import build, dumps, load_scenario, resolve, validate

    text = _docstring_layout()
    doc = tomllib.loads(text)
    assert doc["plugins"] == ["mine", "terms.py"]  # (modules the reader has: none here)
    del doc["plugins"]
    assert {c["name"] for c in doc["controllers"]} >= {"dual", "dual_i", "mine"}
    doc["controllers"] = [c for c in doc["controllers"] if c["name"] != "dual_i"]  # (a plugin's term)
    spec = validate(doc)
    sc = build(spec)
    assert [c.name for c in sc.controllers] == [c["name"] for c in doc["controllers"]]
    path = tmp_path / "layout.toml"
    path.write_text(dumps(resolve(spec)))
    _, again = load_scenario(str(path))
    assert again == resolve(spec)


def test_every_term_the_schema_docstring_suggests_in_a_comment_builds():
    """The docstring's ``# e.g. {kind = ...}`` terms (a composite adaptation with friction columns
    among them) as the terms of a controller of the paper's scenario, run for a few steps."""
    from dualadapt.config import build, load_document, validate

    suggested = re.findall(r"# e\.g\. (\{kind = .*\})", _docstring_layout())
    assert suggested
    for text in suggested:
        term = tomllib.loads(f"t = {text}")["t"]
        doc, _ = load_document("paper")
        doc["controllers"] = [{"name": "suggested", "model_scale": 0.7,
                               "terms": [term, {"kind": "sliding_feedback", "kd": 50.0}]}]
        sc = build(validate(doc))
        r = sc.simulate("suggested", t_final=0.01)
        assert r.ok, (text, r.message)
