#!/usr/bin/env python3
"""Transcripts the front pages show (README.md, docs/index.md), made by running the command.

In a Markdown file a transcript is written as::

    <!-- transcript: mwip-fmi info build/fmus/MwipLQR.fmu -->
    ```text
    $ mwip-fmi info build/fmus/MwipLQR.fmu
    ...what it printed...
    ```

``python docs/transcripts.py`` runs each command (after ``python build_fmu.py``) in a fresh
folder that sees the repository's build/, and rewrites the block with what it printed and its
exit code; ``--check`` (run by tests/test_site.py) lists the blocks that differ and exits 1.
"""
from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGES = ("README.md", "docs/index.md")
BLOCK = re.compile(r"(?P<head><!-- transcript: (?P<cmd>[^>]+?) -->\n```text\n)(?P<body>.*?)(?P<tail>```\n)", re.S)
RUNTIME_ID = re.compile(r"(mwip-fmi native runtime) [0-9a-f]{12}")
"""The native runtime's build id changes with its sources; a transcript is compared without it."""


def run(command: str) -> str:
    """``$ command``, what it printed (stdout, then stderr) and its exit code when not 0."""
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "build").symlink_to(ROOT / "build", target_is_directory=True)
        env = {**os.environ, "COLUMNS": "100", "NO_COLOR": "1"}
        words = shlex.split(command)
        exe = str(Path(sys.executable).with_name(words[0]))
        r = subprocess.run([exe if Path(exe).exists() else words[0], *words[1:]], cwd=tmp, env=env,
                           capture_output=True, text=True, timeout=300)
    text = f"$ {command}\n{r.stdout}{r.stderr}"
    return text + ("" if r.returncode == 0 else f"(exit code {r.returncode})\n")


def normal(text: str) -> str:
    return RUNTIME_ID.sub(r"\1 ID", text)


def refresh(text: str) -> tuple[str, list[str]]:
    """``text`` with every transcript rerun, and the commands whose output changed."""
    changed: list[str] = []

    def rep(m: re.Match) -> str:
        body = run(m.group("cmd"))
        if normal(body) != normal(m.group("body")):
            changed.append(m.group("cmd"))
        return m.group("head") + body + m.group("tail")

    return BLOCK.sub(rep, text), changed


def main(argv: list[str] | None = None) -> int:
    check = "--check" in (sys.argv[1:] if argv is None else argv)
    stale = []
    for rel in PAGES:
        path = ROOT / rel
        new, changed = refresh(path.read_text())
        stale += [f"{rel}: {c}" for c in changed]
        if changed and not check:
            path.write_text(new)
    for line in stale:
        print(line)
    if check and stale:
        print("stale transcripts: run `python docs/transcripts.py`", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
