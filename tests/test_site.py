"""The documentation site: `mkdocs build --strict` (warnings are errors: a broken link or anchor,
a page outside the nav) passes, its generated pages hold the specs' variables and the exit codes,
and a copy with a broken link fails.  The built HTML says what the Markdown says (tests/site_check.py:
every list a list, no comment marker or raw role in the text, no stray emphasis, every heading
and table there), the report is a page, and nothing is loaded from outside the site."""
from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytest.importorskip("mkdocs", reason="mkdocs is not installed (pip install -e '.[docs]'; the test extra has it)")
pytest.importorskip("mkdocstrings", reason="mkdocstrings is not installed (pip install -e '.[docs]')")


def _build(root: Path, site: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(root / "mkdocs.yml"),
                           "-d", str(site)], capture_output=True, text=True, timeout=600, cwd=root)


def _copy(tmp_path: Path) -> Path:
    root = tmp_path / "repo"
    shutil.copytree(ROOT / "docs", root / "docs")
    for name in ("mkdocs.yml", "CHANGELOG.md"):
        shutil.copy(ROOT / name, root / name)
    (root / "report").symlink_to(ROOT / "report")
    return root


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """The site built once from the repository (strict)."""
    out = tmp_path_factory.mktemp("site") / "site"
    r = _build(ROOT, out)
    assert r.returncode == 0, r.stderr[-4000:]
    return out


def _sources() -> dict[str, str]:
    """Each page's Markdown as MkDocs renders it (after docs/hooks.py), by URL folder."""
    import importlib.util
    from types import SimpleNamespace

    spec = importlib.util.spec_from_file_location("mwip_docs_hooks", ROOT / "docs" / "hooks.py")
    hooks = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hooks)
    out = {}
    for md in sorted((ROOT / "docs").glob("*.md")):
        page = SimpleNamespace(file=SimpleNamespace(src_uri=md.name))
        out["" if md.name == "index.md" else f"{md.stem}/"] = hooks.on_page_markdown(md.read_text(), page, None, None)
    page = SimpleNamespace(file=SimpleNamespace(src_uri="report/REPORT.md"))
    out["report/REPORT/"] = hooks.on_page_markdown((ROOT / "report" / "REPORT.md").read_text(), page, None, None)
    return out


def test_site_builds_strict_with_generated_pages(tmp_path):
    r = _build(ROOT, tmp_path / "site")
    assert r.returncode == 0, r.stderr[-4000:]
    html = (tmp_path / "site" / "variables" / "index.html").read_text()
    from mwip_fmi.core.params import SPECS

    row = re.search(r"<code>m_b</code></td>\s*<td>parameter</td>\s*<td>Real</td>\s*<td>([^<]*)</td>", html)
    assert row and row.group(1) == SPECS["m_b"].unit, "the plant's m_b row is not the spec's"
    assert "MwipPID" in html and "<code>kp_b</code>" in html
    home = (tmp_path / "site" / "index.html").read_text()
    assert "stopped early" in home and "<td>130</td>" in home
    assert "Unreleased" in (tmp_path / "site" / "changelog" / "index.html").read_text()


def test_nav_lists_every_page():
    """A page added to docs/ without a nav line would be an orphan (strict mode says so too)."""
    nav = set(re.findall(r"^\s+- [^:]+: ([\w./-]+\.md)$", (ROOT / "mkdocs.yml").read_text(), re.M))
    pages = {p.relative_to(ROOT / "docs").as_posix() for p in (ROOT / "docs").glob("*.md")}
    pages.add("report/REPORT.md")  # added by docs/hooks.py from the repository's report/
    assert pages == nav, (pages - nav, nav - pages)


def test_nav_is_four_groups_that_fit_one_line():
    """20 flat items wrapped the theme's bar into three lines that hid anchor targets."""
    import yaml

    nav = yaml.safe_load((ROOT / "mkdocs.yml").read_text().split("\nnav:\n", 1)[1].join(["nav:\n", ""]))["nav"]
    assert [next(iter(item)) for item in nav] == ["Home", "Getting started", "Guides", "Reference", "Background"]
    assert sum(len(next(iter(item))) for item in nav) < 60


def test_every_page_renders_its_markdown(site):
    from site_check import site_problems

    sources = _sources()
    problems = site_problems(site, sources)
    assert not problems, "\n".join(problems)
    checked = {p.parent.relative_to(site).as_posix() + "/" for p in site.rglob("index.html")}
    assert set(sources) - {""} <= checked, "a page was not built"


FAULTS = """# Faults

## A list

The run:
- stops at 5 s
- exits 0

The best reading is `<!-- value report.best_reading -->body_181<!-- /value -->`, at
<!-- value report.best_score -->12/14<!-- /value --> claims.

Desired: x2* = dth_w* (given), G_b sin(x1*) = D_w x2*.

See :class:`~mwip_fmi.cosim.component.ComponentPool`.

| a | b |
|---|---|
| 1 | 2 |

## Nested

- a parent
  - a child
- a Ctrl-C exits
  130. Then it stops.
"""


def test_the_checker_finds_each_fault_of_a_page(tmp_path):
    """A page with the faults the site had (a list without a blank line before it, value markers,
    math stars, a raw role, a list nested by 2 spaces, a wrapped line that starts with "130."),
    built without the project's hooks and extensions: the checker names each one."""
    from site_check import site_problems

    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "index.md").write_text(FAULTS)
    (tmp_path / "mkdocs.yml").write_text("site_name: faults\nmarkdown_extensions: [tables]\n")
    r = _build(tmp_path, tmp_path / "site")
    assert r.returncode == 0, r.stderr
    problems = site_problems(tmp_path / "site", {"": FAULTS + "\n## A heading the page lacks\n\n| x |\n|---|\n"})
    text = "\n".join(problems)
    for kind in ("a list inside a paragraph", "a comment marker in the text", "a value marker left in the page",
                 "an unintended emphasis", "a raw Sphinx role", "the heading 'A heading the page lacks'",
                 "2 tables in the Markdown, 1 in the page", "nested list items in the Markdown, 0 in the page",
                 "'130. Then it stops.' starts with a number and a dot"):
        assert kind in text, (kind, problems)


def test_report_is_a_page_with_its_figures(site):
    page = site / "report" / "REPORT" / "index.html"
    assert page.exists()
    from lxml import html

    tree = html.fromstring(page.read_bytes())
    images = tree.xpath("//div[@role='main']//img/@src")
    assert len(images) >= 10 and all((page.parent / src).resolve().is_file() for src in images), images
    links = html.fromstring((site / "reproduction" / "index.html").read_bytes()).xpath("//a/@href")
    assert any((site / "reproduction" / h).resolve() == page.parent for h in links if "REPORT" in h), links


def test_nothing_loads_from_outside_and_no_build_file_is_copied(site):
    """Offline, the site is whole: no script, style sheet or font from a CDN; code highlighted at
    build time with the style sheet served beside it; docs/hooks.py and docs/include.py not copied."""
    from lxml import html

    for page in site.rglob("*.html"):
        tree = html.fromstring(page.read_bytes())
        outside = [u for u in tree.xpath("//script/@src | //link/@href | //img/@src") if re.match(r"(https?:)?//", u)]
        assert not outside, (page, outside)
    for css in site.rglob("*.css"):
        assert not re.search(r"url\(\s*['\"]?(https?:)?//|@import", css.read_text(errors="replace")), css
    assert not list(site.rglob("*.py")), "build files copied into the site"
    guide = html.fromstring((site / "user-guide" / "index.html").read_bytes())
    assert guide.xpath("//div[contains(@class, 'highlight')]//span[@class]"), "no highlighted code"
    assert ".highlight" in (site / "css" / "pygments.css").read_text()


def test_a_broken_link_fails_the_strict_build(tmp_path):
    root = _copy(tmp_path)
    page = root / "docs" / "user-guide.md"
    page.write_text(page.read_text() + "\nSee [the FMUs](fmus.md#no-such-section) and [gone](gone.md).\n")
    r = _build(root, tmp_path / "site")
    assert r.returncode != 0 and "no-such-section" in r.stderr and "gone.md" in r.stderr, r.stderr[-3000:]


def _api_entries() -> list[tuple[str, object]]:
    """The objects docs/api.md renders (``::: dotted.name``)."""
    import importlib

    out = []
    for name in re.findall(r"^::: ([\w.]+)$", (ROOT / "docs" / "api.md").read_text(), re.M):
        try:
            out.append((name, importlib.import_module(name)))
        except ImportError:
            module, attr = name.rsplit(".", 1)
            out.append((name, getattr(importlib.import_module(module), attr)))
    return out


def test_api_entries_have_numpydoc_sections_and_an_example():
    """Each function of the API page has a Parameters and a Returns table and an example; each class
    an example (the controller classes share Controller's), so the page is more than signatures."""
    import inspect

    from mwip_fmi.core.controllers import Controller

    entries = _api_entries()
    names = {n.rsplit(".", 1)[-1] for n, _ in entries}
    assert {"run", "read_system", "simulate", "ComponentPool", "SimResult", "Controller", "SMC1", "SMC2", "LQR",
            "PID", "make_controller", "build_fmus", "build_ssps"} <= names
    for name, obj in entries:
        doc = inspect.getdoc(obj) or ""
        if inspect.isfunction(obj):
            for section in ("Parameters\n----------", "Returns\n-------", "Examples\n--------"):
                assert section in doc, f"{name} has no {section.splitlines()[0]} section"
        elif inspect.isclass(obj) and not (issubclass(obj, Controller) and obj is not Controller):
            assert "Examples\n--------" in doc, f"{name} has no example"


def test_api_examples_run(tmp_path, monkeypatch):
    """The examples of the API page run as written, in a folder that sees the built FMUs."""
    import doctest

    from docs_harness import fresh_folder
    from helpers import ensure_built

    ensure_built()
    monkeypatch.chdir(fresh_folder(tmp_path / "repo"))
    finder, runner = doctest.DocTestFinder(recurse=False), doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    ran = 0
    for name, obj in _api_entries():
        for test in finder.find(obj, name, globs={}):
            ran += len([e for e in test.examples if not e.options.get(doctest.SKIP)])
            runner.run(test)
    assert runner.failures == 0 and ran >= 15, (runner.failures, ran)


def test_api_page_shows_tables_and_the_parameter_fields(site):
    from lxml import html

    from mwip_fmi.core.params import SPECS

    tree = html.fromstring((site / "api" / "index.html").read_bytes())
    main = tree.xpath("//div[@role='main']")[0]
    text = " ".join(main.itertext())
    assert "Parameters:" in text or "Parameters" in [t.strip() for t in main.xpath(".//th//text() | .//span//text()")]
    assert len(main.findall(".//table")) >= 10
    for gain in ("lam1", "mu3", "q_th_b", "kp_b", "m_b"):
        row = main.xpath(f".//td[code='{gain}']/following-sibling::td[1]")
        assert row and row[0].text_content() == SPECS[gain].unit, gain


def test_the_options_page_lists_every_option_of_every_command(site):
    """docs/cli.md's tables are generated from the parsers: every option of every command is a row,
    with its default, and no row names an option the parser lacks."""
    from lxml import html

    from mwip_fmi.cli import parser, subcommands

    main = html.fromstring((site / "cli" / "index.html").read_bytes()).xpath("//div[@role='main']")[0]
    tables = {h.text_content().replace("¶", "").strip(): h.getnext() for h in main.iter("h2")}
    for name, (sub, _) in subcommands(parser()).items():
        want = {", ".join(a.option_strings) or f"{a.dest} (positional)": a for a in sub._actions
                if not isinstance(a, (argparse._HelpAction, argparse._VersionAction))}
        table = tables[f"mwip-fmi {name}"]
        while table is not None and table.tag not in ("table", "h2"):
            table = table.getnext()
        if not want:
            assert table is None or table.tag == "h2", name
            continue
        rows = {tr.xpath("td[1]")[0].text_content(): tr for tr in table.xpath(".//tr[td]")}
        assert set(rows) == set(want), (name, set(rows) ^ set(want))
        for key, action in want.items():
            default = rows[key].xpath("td[3]")[0].text_content()
            shown = action.default not in (None, False) and action.nargs != 0
            assert default == (str(action.default) if shown else ""), (name, key, default)


def test_the_front_pages_transcripts_are_what_the_commands_print():
    """The README's and the home page's `info` and `run` transcripts are rerun and compared."""
    import importlib.util

    from helpers import ensure_built

    ensure_built()
    spec = importlib.util.spec_from_file_location("mwip_docs_transcripts", ROOT / "docs" / "transcripts.py")
    transcripts = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(transcripts)
    for rel in transcripts.PAGES:
        text = (ROOT / rel).read_text()
        blocks = transcripts.BLOCK.findall(text)
        assert len(blocks) == 2 and "(exit code 3)" in text and "variables (" in text, rel
        assert transcripts.refresh(text)[1] == [], f"{rel}: stale transcripts (python docs/transcripts.py)"
    assert "`MwipPID`:" in (ROOT / "README.md").read_text() and "![Fig. 3" in (ROOT / "README.md").read_text()
