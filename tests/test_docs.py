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
    for name in column_names(1):
        pattern = re.sub(r"_1(?=_|$)", "_{i}", name)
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
