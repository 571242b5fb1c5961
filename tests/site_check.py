"""Checks of the built documentation site: the HTML says what the Markdown says (tests/test_site.py).

Python-Markdown drops silently what it does not understand: a list with no blank line before it
becomes part of the paragraph above, a comment at the start of a line ends a paragraph, a ``*`` in
``dth_w*`` opens an emphasis that runs to the next one, and an unconverted Sphinx role stays text.
``mkdocs build --strict`` sees none of it, so these checks read the built pages.
"""
from __future__ import annotations

import re
from pathlib import Path

from lxml import etree
from lxml import html as lhtml

LIST_LINE = re.compile(r"^\s*(?:[-*+]|\d+\.)\s+\S")
ROLE = re.compile(r":(?:class|mod|func|data|meth|attr|obj|exc|ref|py:\w+):(?=[`\w~.])")
MARKER = re.compile(r"<!--|-->")
VALUE_MARK = re.compile(r"<!-- (?:/value|value [a-z0-9_]+\.[\w.-]+) -->")
"""A marked value of docs/include.py (`<!-- value NAME -->` in upper case is its placeholder)."""
FENCE = re.compile(r"^\s*(```|~~~)")


def _content(tree):
    """The page's own content (not the theme's navigation)."""
    main = tree.xpath("//div[@role='main']")
    return main[0] if main else tree


def _text(el) -> str:
    return "".join(el.itertext())


def page_problems(page: Path, source: str | None = None) -> list[str]:
    """What the built ``page`` (an index.html) gets wrong; ``source`` is its Markdown, if any."""
    name = page.as_posix()
    tree = lhtml.fromstring(page.read_bytes())
    main = _content(tree)
    problems: list[str] = []
    for p in main.iter("p", "li", "td"):
        lines = _text(p).split("\n")
        runs = [ln for ln in lines[1:] if LIST_LINE.match(ln)]
        if p.tag == "p" and runs:
            problems.append(f"{name}: a list inside a paragraph (no blank line before it?): {runs[0].strip()[:70]!r}")
    text = "".join(t for t in main.xpath(".//text()[not(ancestor::code)]"))
    code = "".join(main.xpath(".//code//text()"))
    for m in [*MARKER.finditer(text), *VALUE_MARK.finditer(code)]:
        problems.append(f"{name}: a comment marker in the text: {m.string[max(0, m.start() - 30):m.end() + 30]!r}")
    for m in ROLE.finditer(_text(main)):
        problems.append(f"{name}: a raw Sphinx role: {m.string[max(0, m.start() - 20):m.end() + 40]!r}")
    for c in main.iter(etree.Comment):
        if "value " in (c.text or "") or "/value" in (c.text or ""):
            problems.append(f"{name}: a value marker left in the page: <!--{c.text}-->")
    for em in main.iter("em", "strong"):
        before = em.getprevious().tail if em.getprevious() is not None else em.getparent().text
        after = em.tail or ""
        words = len(_text(em).split())
        if (before and re.search(r"[\w^]\Z", before)) or re.match(r"\w", after) or words > 40:
            problems.append(f"{name}: an unintended emphasis ({words} words): {_text(em)[:70]!r}")
    if source is not None:
        problems += structure_problems(name, main, source)
    return problems


def _outside_fences(source: str) -> list[str]:
    out, fenced = [], False
    for line in source.splitlines():
        if FENCE.match(line):
            fenced = not fenced
            continue
        if not fenced:
            out.append(line)
    return out


def structure_problems(name: str, main, source: str) -> list[str]:
    """Every heading of the Markdown is a heading of the page, and there are as many tables."""
    lines = _outside_fences(source)
    problems = []
    headings = {" ".join(_text(h).replace("¶", "").replace("*", "").split()) for h in main.iter("h1", "h2", "h3", "h4", "h5", "h6")}
    for line in lines:
        m = re.match(r"^(#{1,6})\s+(.*?)\s*#*\s*$", line)
        if m:
            want = " ".join(re.sub(r"[`*]", "", re.sub(r"\\(\W)", r"\1", m.group(2))).split())
            if not any(want in h or h in want for h in headings):
                problems.append(f"{name}: the heading {want!r} is not a heading of the page")
    tables = sum(1 for a, b in zip(lines, lines[1:]) if a.lstrip().startswith("|")
                 and re.match(r"^\s*\|?\s*:?-{3,}", b))
    found = len(main.findall(".//table"))
    if found < tables:
        problems.append(f"{name}: {tables} tables in the Markdown, {found} in the page")
    # a list item indented under another: nested in the page too (Python-Markdown alone wants 4
    # spaces and flattens a 2-space one into its parent's list)
    nested = sum(1 for line in lines if re.match(r"^ {2,}(?:[-*+]|\d+\.) \S", line))
    found = len(main.findall(".//li//li"))
    if found < nested:
        problems.append(f"{name}: {nested} nested list items in the Markdown, {found} in the page")
    problems += [f"{name}: {line.strip()[:50]!r} starts with a number and a dot but no item before it has the "
                 "number before it: the site makes it a numbered list (reflow the line)" for line in _stray_numbers(lines)]
    return problems


def _stray_numbers(lines: list[str]) -> list[str]:
    """Lines "N. ..." (N > 1) with no "N-1. ..." at their indent since the last heading: a wrapped
    line of a sentence ("... exits\n  130. SIGTERM ..."), which the list extension reads as a list."""
    stray, seen = [], set()
    for line in lines:
        if re.match(r"^#{1,6}\s", line):
            seen = set()
            continue
        m = re.match(r"^( *)(\d+)\. \S", line)
        if m:
            at = (len(m.group(1)), int(m.group(2)))
            if at[1] != 1 and (at[0], at[1] - 1) not in seen:
                stray.append(line)
            seen.add(at)
    return stray


def site_problems(site: Path, sources: dict[str, str]) -> list[str]:
    """Every page of the built ``site``; ``sources`` maps a page's URL folder ('' for the home,
    'user-guide/') to its Markdown (after the hooks)."""
    problems: list[str] = []
    for page in sorted(site.rglob("index.html")):
        url = page.parent.relative_to(site).as_posix()
        url = "" if url == "." else url + "/"
        if url.startswith(("search/", "404")):
            continue
        problems += page_problems(page, sources.get(url))
    return problems
