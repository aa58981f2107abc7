"""``flexdeploy paper --quick``: every figure and the summary, numbers equal to direct runs."""

from __future__ import annotations

import re

import pytest

from flexdeploy import load_model, simulate
from flexdeploy.cli import main
from flexdeploy.paper import case_overrides, numbers


@pytest.fixture(scope="module")
def paper_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    assert main(["paper", "--quick", "--quiet", "--out", str(out)]) == 0
    return out


def test_every_figure_and_report_is_written(paper_dir):
    figs = sorted(p.name for p in paper_dir.glob("fig*.png"))
    assert [f[:5] for f in figs] == [f"fig{k:02d}" for k in range(3, 14)]
    assert all((paper_dir / f).stat().st_size > 10_000 for f in figs)
    html = (paper_dir / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 11 and "<table>" in html


def _row(md: str, quantity: str) -> str:
    for line in md.splitlines():
        if line.startswith(f"| {quantity} |"):
            return line.split("|")[3].strip()
    raise AssertionError(quantity)


def test_summary_numbers_equal_a_direct_run(paper_dir):
    md = (paper_dir / "summary.md").read_text()
    preset, ov = case_overrides("timoshenko", quick=True)
    # the command line documented in summary.md for this case is the same override list
    assert re.search(r"`timoshenko`: `flexdeploy run --preset paper-natural ", md)
    model, _ = load_model(preset=preset, overrides=ov)
    n = numbers(simulate(model))
    assert _row(md, "flexible lock time [s] (natural start)") == f"{n.t_lock:.4f}"
    assert _row(md, "flexible theta_1 at lock [deg] (natural start)") == f"{n.theta1:.2f}"
    assert _row(md, "max tip deflection link 1, phase 1 [% l1] (natural start)") == f"{n.tip1_pct:.3f}"
    assert _row(md, "max tip deflection link 2, phase 1 [% l2] (natural start)") == f"{n.tip2_pct:.3f}"
    assert _row(md, "rigid lock time [s] (fitted start)") == "2.8950"


def test_paper_writes_into_directories_that_hold_other_files(tmp_path, monkeypatch):
    """``paper --docs docs`` regenerates part of a directory of other documents, and a
    rerun of ``paper --out`` writes into its own earlier output: neither is refused as
    ``run --out`` refuses a directory that is not a result."""
    import flexdeploy.paper as paper

    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "theory.md").write_text("kept")
    written = []
    monkeypatch.setattr(paper, "write_docs", lambda d, quick, progress: written.append(d) or d)
    assert main(["paper", "--quiet", "--docs", str(docs)]) == 0
    assert written == [str(docs)] and (docs / "theory.md").read_text() == "kept"
    assert main(["run", "--quiet", "--out", str(docs)]) == 2
