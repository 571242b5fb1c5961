"""Close-match suggestions for a mistyped name ("did you mean 'm_b'?"), as one phrase for every message."""
from __future__ import annotations

import difflib
import re
from collections.abc import Iterable


def close_matches(name: str, known: Iterable[str], n: int = 3) -> list[str]:
    """The known names nearest ``name`` (difflib's ratio, case-insensitive), best first."""
    known = list(known)
    lower = {k.lower(): k for k in known}
    hits = difflib.get_close_matches(name.lower(), list(lower), n=n, cutoff=0.6)
    return [lower[h] for h in hits]


def by_description(word: str, descriptions: dict[str, str], n: int = 3) -> list[str]:
    """Names whose description has ``word`` as a word (``mass`` -> m_w, m_b: "wheel mass", "body mass")."""
    w = word.lower().replace("_", " ")
    if len(w) < 3:
        return []
    return [k for k, d in descriptions.items() if re.search(rf"\b{re.escape(w)}\b", (d or "").lower())][:n]


def did_you_mean(name: str, known: Iterable[str], descriptions: dict[str, str] | None = None) -> str:
    """``" (did you mean 'm_b'?)"`` (or two or three names), or ``""`` when nothing is close.

    ``descriptions`` (name -> text): when no name is spelt alike, the names whose description
    holds ``name`` as a word are offered instead."""
    hits = close_matches(name, known) or by_description(name, descriptions or {})
    if not hits:
        return ""
    return " (did you mean " + " or ".join(repr(h) for h in hits) + "?)"


def with_article(word: str) -> str:
    """``word`` with its article: "an output", "a local"."""
    return f"{'an' if word[:1] in 'aeiou' else 'a'} {word}"
