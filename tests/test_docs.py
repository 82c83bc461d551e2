"""The README's copy of the report table, and the paper's setups written once."""

import ast
from pathlib import Path

import pytest

import helijax as hj
from helijax import _paper as paper
from helijax import _report as rep
from helijax.cli import main

ROOT = Path(__file__).resolve().parent.parent


def test_readme_table_is_the_quick_reports():
    """Regenerate with `helijax report-table` after updating docs/report_quick.md."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    table = rep.report_table((ROOT / "docs" / "report_quick.md").read_text(encoding="utf-8"))
    inside = readme.split(rep.README_BEGIN, 1)[1].split(rep.README_END, 1)[0].strip("\n")
    assert inside == table, "README's report table differs from docs/report_quick.md: run `helijax report-table`"


def test_report_table_command_writes_and_checks(tmp_path, capsys):
    report = tmp_path / "r.md"
    report.write_text("# r\n\ntext\n\n| claim | paper |\n|---|---|\n| a | 1 |\n\n## more\n| not | this |\n")
    readme = tmp_path / "README.md"
    readme.write_text(f"intro\n{rep.README_BEGIN}\n| claim | paper |\n| stale | 0 |\n{rep.README_END}\nafter\n")
    args = ["report-table", "--report", str(report), "--readme", str(readme)]
    assert main([*args, "--check"]) == 1
    assert main(args) == 0
    assert readme.read_text() == f"intro\n{rep.README_BEGIN}\n| claim | paper |\n|---|---|\n| a | 1 |\n{rep.README_END}\nafter\n"
    assert main([*args, "--check"]) == 0
    readme.write_text("no markers\n")
    assert main(args) == 2
    assert "no report-table markers" in capsys.readouterr().err


def test_setups_and_claims_are_apart_and_complete():
    names = {n for n in vars(paper) if n.isupper() and n not in ("SETUPS", "CLAIMS")}
    assert set(paper.SETUPS) | set(paper.CLAIMS) == names
    assert not set(paper.SETUPS) & set(paper.CLAIMS)
    assert paper.FIG6D["d3"][0] == paper.FIG6D_POINTS["d3"] and set(paper.FIG4B) == set(paper.FIG4B_STARTS)


@pytest.mark.parametrize("script", sorted((ROOT / "sweeps").glob("fig*.py")), ids=lambda p: p.stem)
def test_sweep_scripts_take_the_papers_setups_from_paper(script):
    """No script writes the paper's inertias or starts itself (SEC34 was once defined three times)."""
    tree = ast.parse(script.read_text(encoding="utf-8"))
    numbers = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, float)}
    assert not numbers & {0.29, 0.233, 0.236, 0.239, 0.238, 0.053, 0.254, -54.0}, script.name
