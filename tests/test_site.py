"""The documentation site: an API entry per public name, a short README, links that resolve, a strict build."""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import helijax
import helijax.models
import helijax.plot

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"


def _script(name: str):
    spec = importlib.util.spec_from_file_location(f"_docs_{name}", DOCS / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # defines functions only: generation runs under mkdocs-gen-files
    return module


api = _script("gen_api_pages")


# --- (a) every public name has an API entry ------------------------------------------------------


def expected_names() -> set[str]:
    """The public API, computed here from the package (not from the generator's own lists)."""
    import inspect

    # Submodules a process has imported (helijax.cli, helijax.plot) are attributes too, but not names of the facade.
    names = {f"helijax.{n}" for n in dir(helijax) if not n.startswith("_") and not api.is_foreign(getattr(helijax, n))
             and (not inspect.ismodule(getattr(helijax, n)) or n == "models")}
    names |= {f"helijax.plot.{n}" for n in helijax.plot.__all__}
    names |= {f"helijax.models.{n}" for n, obj in vars(helijax.models).items() if isinstance(obj, helijax.Model)}
    return names


def missing_entries(expected: set[str], entries: dict[str, str]) -> list[str]:
    return sorted(expected - set(entries))


def test_every_public_name_has_an_api_entry():
    entries = api.api_entries()
    assert missing_entries(expected_names(), entries) == []
    for name in ("helijax.lyapunov_spectrum", "helijax.SweepSpec", "helijax.DaskExecutor", "helijax.plot.regime_map",
                 "helijax.models.lorenz", "helijax.models.helicopter", "helijax.models.duffing"):
        assert name in entries, name


def test_a_missing_entry_fails_and_a_new_name_gets_a_page(monkeypatch):
    entries = api.api_entries()
    # The check fails when an entry is missing ...
    assert missing_entries(expected_names(), {k: v for k, v in entries.items() if k != "helijax.find_cycle"}) == [
        "helijax.find_cycle"]
    # ... and a name added to the facade gets its page without anyone listing it.
    def brand_new(x: float) -> float:
        """A function that did not exist when the docs were written."""
        return x

    brand_new.__module__ = "helijax._made_up"
    monkeypatch.setattr(helijax, "brand_new", brand_new, raising=False)
    monkeypatch.setattr(helijax, "__all__", [*helijax.__all__, "brand_new"])  # a facade name is in __all__ (tested)
    assert "helijax.brand_new" in expected_names()
    assert api.api_entries()["helijax.brand_new"] == "reference/helijax/brand_new.md"
    assert "::: helijax.brand_new" in api._page(helijax, "brand_new")


def test_names_imported_from_other_packages_are_not_api():
    """A ``from __future__`` feature or another package's class in the facade is a stray, never a page."""
    import __future__

    assert api.is_foreign(__future__.annotations) and api.is_foreign(Path) and api.is_foreign(re)
    assert not api.is_foreign(helijax.SweepSpec) and not api.is_foreign(helijax.models.lorenz)
    assert not api.is_foreign(helijax.TABLE1) and not api.is_foreign(helijax.models)
    assert set(api.stray_names()).isdisjoint(n.split(".", 1)[1] for n in api.api_entries())


# --- (b) the README is short; every relative link resolves ----------------------------------------

_LINK = re.compile(r"(?<!\!)\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)|!\[[^\]]*\]\(([^)\s]+)\)|<img[^>]*\ssrc=\"([^\"]+)\"")
_FENCE = re.compile(r"^(```|~~~)")


def _links(text: str) -> list[str]:
    out, fence = [], False
    for line in text.splitlines():
        if _FENCE.match(line.lstrip()):
            fence = not fence
            continue
        if fence:
            continue
        line = re.sub(r"`[^`]*`", "", line)  # code spans
        out += [next(g for g in m.groups() if g) for m in _LINK.finditer(line)]
    return out


def _slug(heading: str) -> str:
    """Python-Markdown's toc slugify, as MkDocs uses it."""
    import unicodedata

    value = unicodedata.normalize("NFKD", heading).encode("ascii", "ignore").decode("ascii")
    value = re.sub(r"[^\w\s-]", "", value).strip().lower()
    return re.sub(r"[-\s]+", "-", value)


def _anchors(path: Path) -> set[str]:
    anchors, fence = set(), False
    for line in path.read_text(encoding="utf-8").splitlines():
        if _FENCE.match(line.lstrip()):
            fence = not fence
        elif not fence and (m := re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line)):
            anchors.add(_slug(re.sub(r"[`*_]", "", m.group(1))))
    return anchors


def _generated() -> set[str]:
    """The pages the gen-files scripts write when the site is built (paths relative to docs/)."""
    return set(api.api_entries().values()) | {"reference/index.md", "results/report.md", "results/figures.md",
                                              "results/performance.md"}


def broken_links(md: Path, generated: set[str]) -> list[str]:
    """The relative links of one Markdown file that resolve to no file, generated page or heading."""
    bad = []
    for target in _links(md.read_text(encoding="utf-8")):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target) or target.startswith("//"):
            continue  # http:, https:, mailto:: not checked here (the build needs no network)
        path, _, anchor = target.partition("#")
        dest = (md.parent / path).resolve() if path else md.resolve()
        try:
            rel = dest.relative_to(DOCS.resolve()).as_posix()
        except ValueError:
            rel = None
        if not dest.exists() and rel not in generated:
            bad.append(target)
            continue
        if anchor and dest.suffix == ".md" and dest.exists() and anchor not in _anchors(dest):
            bad.append(target)
    return bad


def _sources() -> list[Path]:
    pages = [p for p in DOCS.rglob("*.md") if "scripts" not in p.parts]
    return [ROOT / "README.md", *sorted(pages)]


def test_readme_is_at_most_200_lines():
    n = len((ROOT / "README.md").read_text(encoding="utf-8").splitlines())
    assert n <= 200, f"README.md has {n} lines"


def test_every_relative_link_in_the_readme_and_the_docs_resolves():
    generated = _generated()
    bad = {}
    for md in _sources():
        if md.name == "report_quick.md":
            continue  # a reproduction's own report: its figure links are rewritten by gen_results_pages (below)
        if found := broken_links(md, generated):
            bad[md.relative_to(ROOT).as_posix()] = found
    assert not bad


def stale_references(text: str) -> list[str]:
    """Dotted ``helijax.x.y`` names and ``helijax/x.py`` paths in ``text`` that name nothing in this tree."""
    import importlib

    bad = []
    for ref in sorted(set(re.findall(r"helijax/[A-Za-z_/]+\.py", text))):
        if not (ROOT / ref).exists():
            bad.append(ref)
    for ref in sorted(set(re.findall(r"\bhelijax(?:\.[A-Za-z_]\w*)+", text))):
        parts = ref.split(".")
        for i in range(len(parts), 0, -1):  # the longest importable prefix, then attributes
            try:
                spec = importlib.util.find_spec(".".join(parts[:i]))
            except ModuleNotFoundError:  # a prefix that is a module, not a package
                spec = None
            if spec is not None:
                obj = importlib.import_module(".".join(parts[:i]))
                try:
                    for a in parts[i:]:
                        obj = getattr(obj, a)
                except AttributeError:
                    bad.append(ref)
                break
    return bad


def test_every_module_path_and_dotted_name_in_the_docs_and_the_code_exists():
    # The layout moved 38 flat modules into packages; prose that names a module must follow it.
    files = list(_sources()) + sorted((ROOT / "helijax").rglob("*.py"))
    bad = {f.relative_to(ROOT).as_posix(): found for f in files
           if (found := stale_references(f.read_text(encoding="utf-8")))}
    assert not bad
    assert stale_references("see helijax/_verdicts.py and helijax._evidence.amplitude_trend, helijax.plot.maps") \
        == ["helijax/_verdicts.py", "helijax._evidence.amplitude_trend"]


def test_the_report_page_links_only_figures_that_are_stored():
    results = _script("gen_results_pages")
    page = results.report_page((DOCS / "report_quick.md").read_text(encoding="utf-8"))
    for target in _links(page):
        assert not target.startswith("figures/"), target
        if target.startswith("../figures/"):
            assert (DOCS / target[3:]).exists(), target
    assert "Figures of this section" in page or not list(DOCS.glob("figures/*.png"))


def test_the_link_check_catches_a_broken_link_and_anchor(tmp_path):
    md = DOCS / "getting-started.md"
    bad = tmp_path / "bad.md"
    bad.write_text(f"# T\n\n[ok]({md})\n[gone](nowhere.md)\n[anchor]({md}#no-such-heading)\n"
                   f"[fine]({md}#install)\n`[code](not-a-link.md)`\n")
    assert broken_links(bad, set()) == ["nowhere.md", f"{md}#no-such-heading"]


# --- (c) the site builds with warnings as errors ---------------------------------------------------


@pytest.mark.slow
def test_the_site_builds_strictly_with_every_tutorial_executed(tmp_path):
    have_mkdocs = importlib.util.find_spec("mkdocs") is not None
    if not have_mkdocs and not os.environ.get("CI"):
        pytest.skip("mkdocs is not installed (pip install -e '.[docs]'); CI always runs this")
    site = tmp_path / "site"
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)], cwd=ROOT,
                       capture_output=True, text=True, env=env, timeout=1800)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-4000:]
    for name, page in api.api_entries().items():
        html = (site / page).with_suffix(".html").read_text(encoding="utf-8")
        assert f'id="{name}"' in html or f"<h1" in html and name in html, name
    for tutorial in ("own-ode", "paper", "ensembles", "continuation"):
        html = (site / "tutorials" / f"{tutorial}.html").read_text(encoding="utf-8")
        assert "Traceback" not in html, tutorial
        assert "<svg" in html or tutorial == "continuation", tutorial  # the figures drawn by the executed code
    shutil.rmtree(site)


def pytest_commands(text: str) -> list[str]:
    """The ``python -m pytest ...`` commands of a text, split at ``&&`` and stripped."""
    return [seg.strip() for line in text.splitlines() for seg in line.split("&&")
            if seg.strip().startswith("python -m pytest")]


def test_ci_runs_the_readmes_test_commands():
    readme = pytest_commands((ROOT / "README.md").read_text(encoding="utf-8"))
    ci = pytest_commands((ROOT / ".ci" / "run").read_text(encoding="utf-8"))
    assert len(readme) == 4 and readme[0].startswith("python -m pytest -q -n 2")  # the fast tier on both cores
    assert readme == ci
    assert pytest_commands("a && python -m pytest -q -x\n  python -m pytest -q -m slow") == \
        ["python -m pytest -q -x", "python -m pytest -q -m slow"]


def undocumented(obj) -> list[str]:
    """Parameters of a public function, or fields a public class declares itself, that its docstring never names.

    mkdocstrings shows the docstring; a field or parameter missing from it is missing from the API page.
    """
    import dataclasses
    import enum
    import inspect

    doc = inspect.getdoc(obj) or ""
    if inspect.isclass(obj):
        if issubclass(obj, enum.Enum):
            return []
        own = set(getattr(obj, "__annotations__", {}))  # declared here, not inherited (diffrax's RK4 fields)
        names = [f.name for f in dataclasses.fields(obj) if f.name in own] if dataclasses.is_dataclass(obj) else []
    elif callable(obj):
        names = [p.name for p in inspect.signature(obj).parameters.values()
                 if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]
    else:
        return []
    return [n for n in names if not re.search(rf"\b{re.escape(n)}\b", doc)]


def test_every_public_field_and_parameter_is_in_its_docstring():
    import inspect

    missing = {n: m for n in helijax.__all__ if not inspect.ismodule(obj := getattr(helijax, n))
               if (m := undocumented(obj))}
    assert not missing

    def f(x, y, *args, **kw):
        """Takes x."""

    assert undocumented(f) == ["y"]
