"""A study's results on disk: written as it goes, resumable, Parquet or CSV.

``OUT/study.json`` holds the plan; ``OUT/parts/part-NNNNNN.{parquet,csv}`` hold finished runs,
each part written to a temporary name and renamed, so an interrupted study keeps every part
it wrote and never a half-written one.  Re-running the same study into ``OUT`` skips the
runs found in the parts.  :meth:`Store.table` writes ``OUT/<name>.{parquet,csv}``: every
row so far, sorted by run index (the same table whatever ran it).

Everything in ``OUT`` is untrusted on a resume: ``study.json`` lists every part with its
SHA-256 (recorded before the part is renamed into place), so a part this study did not write
(another study's rows, injected rows, an edited file), a FIFO, a symlink, a folder, a missing
or foreign ``study.json`` or run indices outside the plan are refused with the reason.
"""
from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import re
import shutil
import stat
import tempfile
from pathlib import Path
from typing import Any, Callable, Iterable

from ..core.params import ParameterError

FORMATS = ("parquet", "csv")
_BOOL = {"settled"}
_INT = {"index", "seed"}
_TEXT = {"controller", "engine", "disturbances", "params", "status", "message"}


def have_pyarrow() -> bool:
    try:
        import pyarrow.parquet  # noqa: F401
    except ImportError:
        return False
    return True


def default_format() -> str:
    return "parquet" if have_pyarrow() else "csv"


class StudyMismatch(ParameterError):
    """``OUT`` holds another study."""


class StudyFolderError(StudyMismatch):
    """``OUT`` is not a study folder this program can trust (planted, tampered or foreign files)."""


_PART_RE = re.compile(r"part-(\d{6})\.(parquet|csv)")
_OWN_TMP_RE = re.compile(r"\.(part|study)-.*\.tmp")  # left by a write that was killed


def _mode() -> int:
    """The mode of a file created under the umask (mkstemp would make it 0600)."""
    old = os.umask(0o022)
    os.umask(old)
    return 0o666 & ~old


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _lstat(path: Path) -> os.stat_result | None:
    try:
        return path.lstat()
    except FileNotFoundError:
        return None


class Store:
    def __init__(self, out: str | Path, spec: dict[str, Any], fmt: str | None = None, name: str = "sweep",
                 fresh: bool = False, runs: int | None = None) -> None:
        if not str(out).strip():
            raise ParameterError("--out is empty: name the folder for the results")
        self.out = Path(out)
        self.fmt = fmt or default_format()
        self.runs = runs  # the plan's number of runs: an index outside [0, runs) is refused
        if self.fmt not in FORMATS:
            raise ParameterError(f"format {self.fmt!r}: choose one of {', '.join(FORMATS)}")
        if self.fmt == "parquet" and not have_pyarrow():
            raise ParameterError('Parquet output needs pyarrow: pip install "mwip-fmi[parquet]" (or --format csv)')
        if self.out.exists() and not self.out.is_dir():
            raise ParameterError(f"--out {self.out}: exists and is not a folder")
        self.name = name
        self.parts = self.out / "parts"
        self.meta = meta = self.out / "study.json"
        self._mode = _mode()
        self._check_entry(self.parts, "a folder")
        self._check_entry(meta, "a file")
        if fresh and self.parts.exists():
            shutil.rmtree(self.parts)
        old = self._read_meta() if meta.exists() else None
        if self.parts.exists() and any(self.parts.iterdir()) and old is None:
            raise StudyFolderError(f"{self.out} has results in parts/ but no study.json: it is not a study folder of "
                                   "this program, or its plan was lost; use another --out, or --fresh to discard "
                                   "them")
        if old is not None and self.parts.exists():
            if old.get("plan") != spec:
                plan = old.get("plan") if isinstance(old.get("plan"), dict) else {}
                diff = sorted(k for k in set(plan) | set(spec) if plan.get(k) != spec.get(k))
                raise StudyMismatch(f"{self.out} holds another study (different {', '.join(diff)}); "
                                    "use another --out, or --fresh to discard it")
        self._listed: dict[str, str] = {}
        if old is not None and self.parts.exists():
            listed = old.get("parts", {})
            if not isinstance(listed, dict) or not all(isinstance(v, str) for v in listed.values()):
                raise StudyFolderError(f"{self.meta}: its list of parts is not a table of names and digests; "
                                       "use another --out, or --fresh")
            self._listed = dict(listed)
        self.parts.mkdir(parents=True, exist_ok=True)
        self._check_parts()
        kept = old if old is not None and old.get("plan") == spec else {}  # notes of this study (kernel, ...)
        self._write_json(meta, {**kept, "plan": spec, "parts": self._listed})
        # numbered after the highest part present (an interrupted write can leave a gap)
        self._n = max((int(p.stem.split("-")[1]) for p in self._part_files()), default=0)

    def _check_entry(self, path: Path, what: str) -> None:
        st = _lstat(path)
        if st is None:
            return
        if stat.S_ISLNK(st.st_mode):
            raise StudyFolderError(f"{path} is a symbolic link: results are written only inside --out; remove it, "
                                   "or use another --out")
        if (what == "a folder") != stat.S_ISDIR(st.st_mode) or not (stat.S_ISDIR(st.st_mode)
                                                                   or stat.S_ISREG(st.st_mode)):
            raise StudyFolderError(f"{path} is not {what}; remove it, or use another --out")

    def _read_meta(self) -> dict[str, Any]:
        try:
            data = json.loads(self.meta.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError) as e:
            raise StudyFolderError(f"{self.meta} cannot be read ({e}); use another --out, or --fresh") from None
        if not isinstance(data, dict) or not isinstance(data.get("plan"), dict):
            raise StudyFolderError(f"{self.meta} is not a study description (no plan); use another --out, or --fresh")
        return data

    def _check_parts(self) -> None:
        """Every entry of parts/ is a regular file this study listed with this content; leftovers of
        its own killed writes are removed; a listed part that never got its name is forgotten.
        (A part is known by its content: one renamed, e.g. by hand, is still this study's.)"""
        known, verified = set(self._listed.values()), {}
        for p in sorted(self.parts.iterdir()):
            st = p.lstat()
            if _OWN_TMP_RE.fullmatch(p.name) and stat.S_ISREG(st.st_mode):
                p.unlink()
                continue
            if not _PART_RE.fullmatch(p.name):
                raise StudyFolderError(f"{p}: not a part of a study (unexpected name); remove it, or use another "
                                       "--out")
            if not stat.S_ISREG(st.st_mode):
                raise StudyFolderError(f"{p} is not a regular file (a link, folder or FIFO); remove it, or use "
                                       "another --out")
            digest = _sha256(p)
            if digest not in known:
                raise StudyFolderError(f"{p} is not a part this study wrote (not listed in study.json, or changed "
                                       "since); remove it, or use --fresh")
            verified[p.name] = digest
        self._listed = verified

    def _part_files(self) -> list[Path]:
        return sorted(p for p in self.parts.iterdir() if _PART_RE.fullmatch(p.name))

    def done(self) -> set[int]:
        """Indices of the runs already in the parts."""
        return {int(r["index"]) for r in self.rows(columns=["index"])}

    def rows(self, columns: list[str] | None = None) -> Iterable[dict[str, Any]]:
        for p in self._part_files():
            try:
                rows = list(_read(p, columns))
            except Exception as e:  # a reader may raise anything on a damaged file
                raise StudyFolderError(f"{p} cannot be read ({type(e).__name__}: {e}); remove it, or use "
                                       "--fresh") from None
            for r in rows:
                i = r.get("index")
                if not isinstance(i, int) or isinstance(i, bool) or (self.runs is not None
                                                                     and not 0 <= i < self.runs):
                    raise StudyFolderError(f"{p}: run index {i!r} is not one of this plan's "
                                           f"{self.runs if self.runs is not None else ''} runs; remove it, or use "
                                           "--fresh")
                yield r

    def write(self, rows: list[dict[str, Any]]) -> None:
        """One part, atomically (temporary file in the same folder, then rename)."""
        if rows:
            self._add_part(lambda tmp: _write(tmp, rows, self.fmt))

    def _add_part(self, fill: Callable[[Path], Any]) -> None:
        """A new part: ``fill`` writes it as a temporary file in ``parts/``, which gets its name last."""
        self._n += 1
        final = self.parts / f"part-{self._n:06d}.{self.fmt}"
        fd, tmp = tempfile.mkstemp(prefix=".part-", suffix=".tmp", dir=self.parts)
        os.close(fd)
        try:
            fill(Path(tmp))
            os.chmod(tmp, self._mode)
            # listed before it gets its name: a kill in between leaves a listed part that is missing
            # (forgotten on resume), never a part that is not listed
            self._listed[final.name] = _sha256(Path(tmp))
            self.note(parts=self._listed)
            os.replace(tmp, final)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    def table(self) -> Path:
        """``OUT/<name>.<fmt>``: all rows so far, sorted by run index."""
        # one row per index (a part written again after an interrupt at the wrong moment)
        rows = sorted({int(r["index"]): r for r in self.rows()}.values(), key=lambda r: int(r["index"]))
        path = self.out / f"{self.name}.{self.fmt}"
        fd, tmp = tempfile.mkstemp(prefix=f".{self.name}-", suffix=".tmp", dir=self.out)
        os.close(fd)
        try:
            _write(Path(tmp), rows, self.fmt)
            os.chmod(tmp, self._mode)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return path

    def compact(self, table: Path) -> None:
        """Replace the parts by one part with the bytes of ``table`` (:meth:`table`'s file): the
        rows are then stored once, also in git, which keeps one copy of identical files (the
        feasibility study commits its folder).  Resuming reads that one part."""
        old = self._part_files()
        if not old or (len(old) == 1 and _sha256(old[0]) == _sha256(table)):
            return
        # a kill after this part gets its name leaves the rows twice (one per index is read)
        self._add_part(lambda tmp: shutil.copyfile(table, tmp))
        for p in old:  # removed, then unlisted: a kill in between leaves listed parts that are missing
            p.unlink()
        for p in old:
            self._listed.pop(p.name, None)
        self.note(parts=self._listed)

    def note(self, **info: Any) -> None:
        """Add facts to ``study.json`` (e.g. the verification)."""
        data = json.loads(self.meta.read_text())
        data.update(info)
        self._write_json(self.meta, data)

    def _write_json(self, path: Path, data: dict[str, Any]) -> None:
        fd, tmp = tempfile.mkstemp(prefix=".study-", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "w") as f:
                json.dump(data, f, indent=1, default=_json_default)
            os.chmod(tmp, self._mode)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise


def _json_default(v: Any) -> Any:
    return float(v)


def _write(path: Path, rows: list[dict[str, Any]], fmt: str) -> None:
    names = list(rows[0]) if rows else ["index"]
    if fmt == "parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        pq.write_table(pa.Table.from_pylist(rows), path)
        return
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, names)
        w.writeheader()
        for r in rows:
            w.writerow({k: _text(v) for k, v in r.items()})


def _text(v: Any) -> str:
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, float):
        return repr(v)  # round-trips exactly
    return str(v)


def read_table(path: str | Path) -> list[dict[str, Any]]:
    """Rows of a study table (``.parquet`` or ``.csv``), typed."""
    return list(_read(Path(path), None))


def _read(path: Path, columns: list[str] | None) -> Iterable[dict[str, Any]]:
    if path.suffix == ".parquet":
        import pyarrow.parquet as pq

        yield from pq.read_table(path, columns=columns).to_pylist()
        return
    with path.open(newline="") as f:
        for r in csv.DictReader(f):
            yield {k: _typed(k, v) for k, v in r.items() if columns is None or k in columns}


def _typed(k: str, v: str) -> Any:
    if k in _TEXT:
        return v
    if k in _INT:
        return int(v)
    if k in _BOOL:
        return v == "True"
    try:
        return float(v)
    except ValueError:
        return v if v else math.nan
