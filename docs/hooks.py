"""MkDocs hooks of the site (mkdocs.yml ``hooks``): pages generated from the specs, the changelog
included, the report (report/REPORT.md and its figures) added as a page, the Pygments style sheet
served with the site, and links to other repository files outside docs/ shown as paths.

* ``<!-- variables -->``: one table per FMU from ``mwip_fmi.fmu.interface.variables``, the
  source the build writes each modelDescription.xml from;
* ``<!-- exit-codes -->``: the table of ``mwip_fmi.cosim.exits.CODES``;
* ``<!-- include FILE -->``: FILE of the repository (CHANGELOG.md), its first heading dropped;
* the docs harness's markers (``<!-- value NAME -->``, ``<!-- docs-test: run -->``, ...) are
  dropped: a comment at the start of a line would end the paragraph it stands in.
"""
from __future__ import annotations

import posixpath
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
LINK = re.compile(r"(?<!!)\[([^\]]*)\]\(([^)\s#]+)(#[^)\s]*)?\)")
IMAGE = re.compile(r"!\[([^\]]*)\]\(\.\./(report/[^)\s]+)\)")
REPORT = ROOT / "report"
"""The report `mwip-fmi reproduce --readings --out report` wrote: a page of the site, report/REPORT.md."""
REPORT_FILES = (".md", ".png", ".gif")
HARNESS_MARK = re.compile(r"<!-- (?:/value|value [a-z0-9_]+\.[\w.-]+|docs-test: run|skip: next|transcript: [^>]+) -->")
PYGMENTS_CSS = "css/pygments.css"


def variable_tables() -> str:
    from mwip_fmi.fmu.interface import kinds, model_name, title, variables

    out = []
    for kind in kinds():
        out += [f"## {model_name(kind)}", "", f"{title(kind)}.", "",
                "| name | causality | type | unit | start | description |", "|---|---|---|---|---|---|"]
        for v in variables(kind):
            start = "" if v.start is None else str(v.start).lower() if isinstance(v.start, bool) else f"{v.start:g}" \
                if isinstance(v.start, float) else str(v.start)
            desc = v.description.replace("|", "\\|")
            unit = v.unit if v.kind == "Real" else ""  # as the XML: FMI gives Integer and Boolean no unit
            out.append(f"| `{v.name}` | {v.causality} | {v.kind} | {unit} | {start} | {desc} |")
        out.append("")
    return "\n".join(out)


def exit_code_table() -> str:
    from mwip_fmi.cosim.exits import CODES

    return "\n".join(["| code | meaning |", "|---|---|", *(f"| {c} | {m} |" for c, m in CODES.items())])


def field_tables() -> str:
    """One table per parameter set of mwip_fmi.core.params: its fields from SPECS (docs/include.py)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("mwip_docs_include", DOCS / "include.py")
    inc = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(inc)
    out = []
    for cls in ("PlantParams", "DisturbanceParams", "InitialState", "SMC1Params", "SMC2Params", "LQRParams",
                "PIDParams"):
        out += [f"#### `{cls}`", inc._spec_table(inc._fields(cls), with_nominal=cls == "PlantParams")]
    return "\n".join(out)


def _cell(text: str) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def option_rows(action) -> tuple[str, str, str, str] | None:
    """(option, argument, default, help) of one argparse action, or None for --help."""
    import argparse

    if isinstance(action, (argparse._HelpAction, argparse._VersionAction)) or action.help == argparse.SUPPRESS:
        return None
    name = ", ".join(f"`{o}`" for o in action.option_strings) or f"`{action.dest}` (positional)"
    if action.choices and not isinstance(action.choices, dict):
        arg = " \\| ".join(f"`{c}`" for c in action.choices)
    elif action.nargs == 0:
        arg = ""
    else:
        arg = f"`{action.metavar or action.dest.upper()}`" if action.option_strings else ""
    default = "" if action.default in (None, False, argparse.SUPPRESS) or action.nargs == 0 else f"`{action.default}`"
    return name, arg, default, _cell(action.help or "")


def cli_tables() -> str:
    """One table per `mwip-fmi` command: every option of its argparse parser (mwip_fmi.cli.parser)."""
    from mwip_fmi.cli import parser, subcommands

    out = []
    for name, (sub, summary) in subcommands(parser()).items():
        rows = ["| " + " | ".join(row) + " |" for row in map(option_rows, sub._actions) if row]
        out += [f"## `mwip-fmi {name}`", "", _cell(summary[:1].upper() + summary[1:]) + ".", ""]
        out += ["| option | value | default | meaning |", "|---|---|---|---|", *rows] if rows else \
            ["No options but `--help`."]
        out.append("")
    return "\n".join(out)


def _include(m: re.Match) -> str:
    text = (ROOT / m.group(1)).read_text()
    return re.sub(r"\A# .*\n", "", text)


def _outside(page_src: str, markdown: str) -> str:
    """A link to a repository file outside docs/ (../report/REPORT.md) becomes its path in code."""
    base = posixpath.dirname(page_src)

    def rep(m: re.Match) -> str:
        target = m.group(2)
        if re.match(r"[a-z]+:", target):
            return m.group(0)
        path = (DOCS / base / target).resolve()
        if path.is_relative_to(DOCS):
            return m.group(0)
        if path.is_relative_to(REPORT) and path.suffix in REPORT_FILES and path.exists():
            link = posixpath.relpath(path.relative_to(ROOT).as_posix(), base or ".")
            return f"[{m.group(1)}]({link}{m.group(3) or ''})"
        rel = path.relative_to(ROOT).as_posix() if path.is_relative_to(ROOT) else target
        text = m.group(1)
        return f"{text} (`{rel}`)" if text.strip("`") != rel else f"`{rel}`"
    markdown = IMAGE.sub(lambda m: f"![{m.group(1)}]({posixpath.relpath(m.group(2), base or '.')})", markdown)
    return LINK.sub(rep, markdown)


CODE_SPAN = re.compile(r"(`+).*?\1", re.S)


def _block_stars(block: str) -> str:
    """Escape each ``*`` of a block that closes no emphasis (x2* = dth_w*, x^1*, tau^*): a star
    after a non-space that no opening star (before a non-space, after a space) precedes."""
    out, parts, pos = [], [], 0
    for m in CODE_SPAN.finditer(block):
        parts += [(block[pos:m.start()], False), (m.group(0), True)]
        pos = m.end()
    parts.append((block[pos:], False))
    opened = False
    for text, code in parts:
        if code:
            out.append(text)
            continue
        chars = list(text)
        for i, c in enumerate(chars):
            if c != "*" or (i and chars[i - 1] in "*\\") or (i + 1 < len(chars) and chars[i + 1] == "*"):
                continue
            before = chars[i - 1] if i else " "
            after = chars[i + 1] if i + 1 < len(chars) else " "
            if not before.isspace() and not opened and (after.isspace() or after in ",.;:)]=-"):
                chars[i] = "\\*"
            elif before.isspace() or before in "([" or not opened:
                opened = not after.isspace()
            else:
                opened = False
        out.append("".join(chars))
    return "".join(out)


def math_stars(markdown: str) -> str:
    """The page with its math stars escaped, outside fenced code (see :func:`_block_stars`)."""
    out: list[str] = []
    block: list[str] = []
    fenced = False

    def flush() -> None:
        if block:
            out.append(_block_stars("\n".join(block)))
            block.clear()

    for line in markdown.split("\n"):
        if line.lstrip().startswith(("```", "~~~")):
            flush()
            fenced = not fenced
            out.append(line)
        elif fenced:
            out.append(line)
        elif not line.strip():
            flush()
            out.append(line)
        else:
            block.append(line)
    flush()
    return "\n".join(out)


def on_files(files, config):
    """Add the report and its figures (report/ of the repository) and the Pygments style sheet."""
    from mkdocs.structure.files import File
    from pygments.formatters import HtmlFormatter

    for path in sorted(REPORT.rglob("*")):
        if path.suffix in REPORT_FILES:
            files.append(File.generated(config, path.relative_to(ROOT).as_posix(), abs_src_path=str(path)))
    css = HtmlFormatter(style="default").get_style_defs(".highlight")
    files.append(File.generated(config, PYGMENTS_CSS, content=css))
    return files


def on_page_markdown(markdown: str, page, config, files) -> str:
    markdown = math_stars(HARNESS_MARK.sub("", markdown))
    markdown = markdown.replace("<!-- variables -->", variable_tables())
    markdown = markdown.replace("<!-- exit-codes -->", exit_code_table())
    markdown = markdown.replace("<!-- cli-options -->", cli_tables())
    if "<!-- fields -->" in markdown:
        markdown = markdown.replace("<!-- fields -->", field_tables())
    markdown = re.sub(r"<!-- include ([\w./-]+) -->", _include, markdown)
    return _outside(page.file.src_uri, markdown)
