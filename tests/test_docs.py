"""The docs: the configuration reference is the generated one; the outputs reference names every column."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

from flexdeploy import column_names

DOCS = Path(__file__).parents[1] / "docs"


def _generator():
    spec = importlib.util.spec_from_file_location("gen_config_reference", DOCS / "gen_config_reference.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_config_reference_is_up_to_date():
    gen = _generator()
    assert (DOCS / "config-reference.md").read_text() == gen.generate(), \
        "docs/config-reference.md is stale: run python docs/gen_config_reference.py"


def test_config_reference_covers_every_key():
    from dataclasses import fields

    from flexdeploy import Joint, Link, Mesh, Output, Solver

    text = (DOCS / "config-reference.md").read_text()
    for cls in (Link, Joint, Mesh, Solver, Output):
        for f in fields(cls):
            if f.name != "name":
                assert f"| `{f.name}` |" in text, f.name


def test_outputs_reference_names_every_column():
    text = (DOCS / "outputs.md").read_text()
    from flexdeploy import load_model

    model = load_model(overrides=["joints.1.lock_angle_deg=10"])[0]  # every group of columns present
    for name in column_names(model):
        pattern = re.sub(r"_[12](?=_|$)", "_{i}", name)
        assert f"`{pattern}`" in text, pattern


def test_readme_links_the_docs_and_images():
    readme = (DOCS.parent / "README.md").read_text()
    for target in re.findall(r"\]\((docs/[^)]+)\)", readme):
        assert (DOCS.parent / target).is_file(), target
    for name in ("getting-started.md", "config-reference.md", "outputs.md", "theory.md"):
        assert f"docs/{name}" in readme
    for doc in DOCS.glob("*.md"):
        for target in re.findall(r"\]\(([^)#:]+)\)", doc.read_text()):
            assert (doc.parent / target).exists(), f"{doc.name}: {target}"


def _project_texts():
    root = DOCS.parent
    for top in ("src", "tests", "benchmarks", "docs"):
        for path in (root / top).rglob("*"):
            if path.suffix in (".py", ".md", ".toml") and "__pycache__" not in path.parts:
                yield path, path.read_text(encoding="utf-8")
    for name in ("README.md", "CHANGELOG.md", "testkit.py", "pyproject.toml"):
        yield root / name, (root / name).read_text(encoding="utf-8")


def test_theory_sections_cited_by_the_code_exist():
    """``docs/theory.md §<heading>`` (or ``theory.md §<heading>``) names a heading of
    theory.md; the longest heading that the citation starts with must exist."""
    headings = re.findall(r"^###? (.+)$", (DOCS / "theory.md").read_text(), flags=re.M)
    cited = 0
    for path, text in _project_texts():
        if path == Path(__file__):
            continue
        for tail in re.findall(r"theory\.md §([^\n]+)", text):
            cited += 1
            assert any(tail.startswith(h) for h in headings), f"{path.name}: theory.md §{tail[:40]}"
    assert cited >= 15


def test_docs_and_code_carry_no_development_diary():
    """No work-period numbering, development-day times or commit hashes (hexadecimal words
    of 7-40 digits with both letters and numbers) in src, tests, benchmarks, docs."""
    pattern = re.compile(r"\bsessions? \d|\b\d{1,2}:\d{2}(:\d{2})? UTC\b"
                         r"|\b(?=[0-9a-f]*[a-f])(?=[0-9a-f]*[0-9])[0-9a-f]{7,40}\b", flags=re.I)
    for path, text in _project_texts():
        assert not pattern.search(text), f"{path}: {pattern.search(text).group(0)}"
