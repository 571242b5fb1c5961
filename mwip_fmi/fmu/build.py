"""Build every FMU with pythonfmu (FMI 2.0) and pythonfmu3 (FMI 3.0), bundle the core, put in
the native runtime, validate with fmpy.

Used by ``python build_fmu.py`` and ``mwip-fmi build``.  Rebuilding is skipped when
no source changed (a hash stamp beside the FMUs); validation always runs.  Both
versions come from the same core and interface tables, and every kind the build
iterates (the plant and each registered controller) gets both.  The linux64 and win64
binaries of every FMU are this project's runtime ([`mwip_fmi.fmu.runtime`][mwip_fmi.fmu.runtime]), compiled here
with the system C compiler and mingw-w64; for a platform without its compiler the FMUs keep
pythonfmu's (pythonfmu3's) binary there, with a warning, and the table says which each carries.
The Python of this machine is recorded in the FMUs only with ``record_python``.
"""
from __future__ import annotations

import ast
import hashlib
import os
import shutil
import sys
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..core.controllers import Registry

from .. import fmu_src
from . import ls_ref, runtime

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = Path(__file__).resolve().parents[1]
FMU_SRC = Path(fmu_src.__file__).resolve().parent
"""The slave bases: ``fmu_src/`` of the repository, shipped in the wheel as ``mwip_fmi.fmu_src``."""
IN_REPOSITORY = (ROOT / "pyproject.toml").is_file() and (ROOT / "fmu_src").is_dir()
"""A source checkout (editable install) rather than an installed wheel, whose ROOT is site-packages."""
DEFAULT_OUT = ROOT / "build" if IN_REPOSITORY else Path("build")
"""The repository's build/; for an installed wheel, build/ in the current folder."""

CORE_ROOTS = ("fmu/glue.py", "fmu/glue3.py", *sorted(f"core/controllers/{p.name}" for p in (PACKAGE / "core" / "controllers").glob("*.py")))
"""Where an FMU enters the core (the FMI 2.0 and 3.0 bindings, and every controller module,
found by scanning at run time); [`core_files`][mwip_fmi.fmu.build.core_files] follows the imports from there."""
NOT_BUNDLED = ("_compat.py",)
"""Imported by the package's ``__init__`` but not needed inside an FMU: the old module names."""
FMI_VERSIONS = ("2.0", "3.0")
SLAVE_BASES = {"2.0": "mwip_fmu_base.py", "3.0": "mwip_fmu3_base.py"}
"""The shared slave base of each FMI version (in ``fmu_src/``, with ``mwip_fmu_common.py``)."""


class _Checked:
    problems: list[str]

    @property
    def ok(self) -> bool:
        return not self.problems


@dataclass
class FmuInfo(_Checked):
    kind: str
    path: Path
    fmi_version: str
    n_variables: int
    size: int
    problems: list[str]
    binary: str = ""  # which linux64 binary it carries (runtime.binary_kind)
    binaries: dict[str, str] = field(default_factory=dict)  # platform -> binary (runtime.binary_kinds)


def core_files(roots: tuple[str, ...] = CORE_ROOTS, package: Path = PACKAGE) -> tuple[str, ...]:
    """The modules an FMU needs at run time, relative to ``package``: ``roots`` and every
    module of the package they import (relative imports, also those inside functions),
    with each package's ``__init__.py``.  Derived, so a new module cannot be forgotten."""
    seen: set[str] = set()
    todo = list(roots)
    while todo:
        rel = todo.pop()
        if rel in seen:
            continue
        seen.add(rel)
        parts = Path(rel).parts
        for i in range(len(parts)):  # the enclosing packages
            init = "/".join((*parts[:i], "__init__.py"))
            if init not in seen:
                todo.append(init)
        here = Path(rel).parent.parts
        for node in ast.walk(ast.parse((package / rel).read_text(), rel)):
            if not isinstance(node, ast.ImportFrom) or node.level == 0:
                continue  # absolute imports are third-party (numpy, scipy, pythonfmu)
            base = here[:len(here) - (node.level - 1)] + tuple((node.module or "").split(".") if node.module else ())
            names = [base] if node.module else [base + (a.name,) for a in node.names]
            for mod in names:
                for candidate in ("/".join(mod) + ".py", "/".join((*mod, "__init__.py"))):
                    if (package / candidate).exists():
                        if candidate not in NOT_BUNDLED:
                            todo.append(candidate)
                        break
    return tuple(sorted(seen))


def _registry(registry: "Registry | None"):
    from ..core.controllers import REGISTRY

    return registry or REGISTRY


def _extra_modules(registry: "Registry | None") -> dict[str, Path]:
    """Controller modules of ``registry`` that live outside the package (a registry of one's
    own): bundled as ``core/controllers/<file>`` so that the FMU's core discovers them too."""
    import inspect

    extra = {}
    for rec in _registry(registry):
        src = Path(inspect.getsourcefile(rec.cls)).resolve()
        if PACKAGE not in src.parents:
            extra[f"core/controllers/{src.name}"] = src
    return extra


def _sources(registry: "Registry | None" = None) -> dict[str, Path]:
    """Relative path in the bundled core -> source file."""
    files = {rel: PACKAGE / rel for rel in core_files()}
    files.update(_extra_modules(registry))
    return files


def core_id(registry: "Registry | None" = None) -> str:
    """Module name of the bundled core: ``mwip_core_`` + hash of its sources."""
    h = hashlib.sha256()
    for rel, src in sorted(_sources(registry).items()):
        h.update(rel.encode())
        h.update(src.read_bytes())
    return "mwip_core_" + h.hexdigest()[:12]


TEMPLATES = Path(__file__).resolve().parent / "templates"
SCRIPTS = {"2.0": ("mwip_{kind}_fmu.py", (TEMPLATES / "slave2.py.tmpl").read_text()),
           "3.0": ("mwip_{kind}_fmu3.py", (TEMPLATES / "slave3.py.tmpl").read_text())}
"""Slave script name and text of each FMI version (the module names differ, so FMI 2.0 and
3.0 FMUs of one kind can be loaded into one process)."""


def slaves(registry: "Registry | None" = None) -> dict[str, str]:
    """FMU kind -> model name (file, module and class are unique per FMU: pythonfmu #228)."""
    from .interface import kinds, model_name

    return {k: model_name(k, registry) for k in kinds(registry)}


def slave_script(kind: str, registry: "Registry | None" = None, fmi: str = "2.0") -> str:
    """The pythonfmu (``mwip_<kind>_fmu.py``) or pythonfmu3 (``mwip_<kind>_fmu3.py``) slave
    script of ``kind``, generated at build time."""
    from .interface import model_name, title

    _check_version(fmi)
    return SCRIPTS[fmi][1].format(title=title(kind, registry), model=model_name(kind, registry), kind=kind)


RECORD_ENV = "MWIP_FMI_RECORD_PYTHON"
"""Set to 1: record this machine's Python in the FMUs (as ``mwip-fmi build --record-python``)."""


def record_python_default() -> bool:
    """Whether a build records the building Python when not told: only if ``$MWIP_FMI_RECORD_PYTHON`` is 1."""
    import os

    return os.environ.get(RECORD_ENV, "") == "1"


def _stamp(registry: "Registry | None" = None, record_python: bool = False) -> str:
    import pythonfmu
    import pythonfmu3

    h = hashlib.sha256(core_id(registry).encode())
    for f in sorted(FMU_SRC.glob("*.py")) + [Path(__file__), Path(ls_ref.__file__)]:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    for kind in slaves(registry):
        for fmi in FMI_VERSIONS:
            h.update(slave_script(kind, registry, fmi).encode())
    h.update(pythonfmu.__version__.encode())
    h.update(pythonfmu3.__version__.encode())
    # a new runtime, or a compiler that appeared or went away, means a rebuild
    compilers = [runtime.compiler(p) for p in runtime.PLATFORMS]
    h.update(f"{runtime.runtime_id()} {compilers} {sys.executable} record={record_python}".encode())
    return h.hexdigest()


def fmu_dir(out: Path = DEFAULT_OUT, fmi: str = "2.0") -> Path:
    """The FMI 2.0 FMUs are in ``out/fmus``, the FMI 3.0 ones in ``out/fmus/fmi3``."""
    _check_version(fmi)
    return Path(out) / "fmus" if fmi == "2.0" else Path(out) / "fmus" / "fmi3"


def fmu_path(kind: str, out: Path = DEFAULT_OUT, registry: "Registry | None" = None, fmi: str = "2.0") -> Path:
    """Where ``build`` puts the FMI ``fmi`` FMU of ``kind`` (plant or a controller kind)."""
    from .interface import model_name

    return fmu_dir(out, fmi) / f"{model_name(kind, registry)}.fmu"


def remove_stale_stages(tmpdir: str | None = None) -> list[Path]:
    """Remove the staging folders of builds that were killed (SIGKILL skips the cleanup): they are
    named after their build's process id, so one whose process is gone is removed (only ours)."""
    gone = []
    for d in Path(tmpdir or tempfile.gettempdir()).glob("mwip_stage_*_*"):
        pid = d.name.split("_")[2]
        if not pid.isdigit() or d.is_symlink() or not d.is_dir() or d.stat().st_uid != os.getuid():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:  # its build is gone
            shutil.rmtree(d, ignore_errors=True)
            gone.append(d)
        except OSError:
            pass
    return gone


def _check_version(fmi: str) -> None:
    if fmi not in FMI_VERSIONS:
        raise ValueError(f"FMI version {fmi!r} is not one of {', '.join(FMI_VERSIONS)}")


def _stage_core(stage: Path, registry: "Registry | None") -> list[Path]:
    cid = core_id(registry)
    stage.mkdir(parents=True, exist_ok=True)
    for rel, src in _sources(registry).items():
        dst = stage / cid / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, dst)
    (stage / "mwip_core_id.txt").write_text(cid + "\n")
    return [stage / cid, stage / "mwip_core_id.txt"]


def build_fmus(out: Path = DEFAULT_OUT, force: bool = False, registry: "Registry | None" = None,
               record_python: bool | None = None) -> list[FmuInfo]:
    """Build (if needed) and validate the plant FMU and one FMU per registered controller, as
    FMI 2.0 into ``out/fmus`` and as FMI 3.0 into ``out/fmus/fmi3`` (the FMI 2.0 ones first).

    The Python side of ``mwip-fmi build`` (which also builds the standalone and loop FMUs).

    Parameters
    ----------
    out
        The build folder (default ``build``).
    force
        Rebuild even when the sources did not change.
    registry
        The controllers (default: the package's); may hold controllers defined outside it.
    record_python
        Write this machine's Python into each FMU's record, for C hosts here (default:
        `record_python_default()`); without it no file of an FMU names a path of this machine.

    Returns
    -------
    list of FmuInfo
        One per FMU: its path, size, whether it was rebuilt, and its validation problems
        (``ok`` is true when there are none).

    Examples
    --------
    Not run by the tests (it writes ``build/``; ``mwip-fmi build`` runs it):

    >>> from pathlib import Path
    >>> from mwip_fmi.fmu.build import build_fmus
    >>> infos = build_fmus(Path("build"))  # doctest: +SKIP
    >>> all(i.ok for i in infos), sorted({i.path.name for i in infos})[:2]  # doctest: +SKIP
    (True, ['MwipLQR.fmu', 'MwipPID.fmu'])
    """
    if record_python is None:
        record_python = record_python_default()
    from ..cosim.files import atomic_file
    from .inspect import archive_imports

    kinds = slaves(registry)
    targets = [(fmi, kind) for fmi in FMI_VERSIONS for kind in kinds]
    for fmi in FMI_VERSIONS:
        fmu_dir(out, fmi).mkdir(parents=True, exist_ok=True)
    stamp_file = fmu_dir(out) / ".stamp"
    stamp = _stamp(registry, record_python)
    fresh = (not force and stamp_file.exists() and stamp_file.read_text() == stamp
             and all(fmu_path(k, out, registry, fmi).exists() for fmi, k in targets))
    if not fresh:
        stamp_file.unlink(missing_ok=True)
        remove_stale_stages()
        with tempfile.TemporaryDirectory(prefix=f"mwip_stage_{os.getpid()}_") as tmp:
            project_files = _stage_core(Path(tmp) / "core", registry)
            natives = _build_natives(Path(tmp))
            scripts = Path(tmp) / "slaves"
            scripts.mkdir()
            common = shutil.copy2(FMU_SRC / "mwip_fmu_common.py", scripts)
            for fmi, kind in targets:
                base = shutil.copy2(FMU_SRC / SLAVE_BASES[fmi], scripts)  # importable beside the scripts
                built = _build_one(fmi, kind, scripts, [*project_files, Path(common), Path(base)], registry)
                if natives[fmi]:
                    model = fmu_path(kind, out, registry).stem
                    with zipfile.ZipFile(built) as z:
                        requires = archive_imports(z, module_level=True)
                    runtime.install(built, natives[fmi], model, runtime.record(model, requires, record_python), fmi)
                ls_ref.add(built)  # the fmi-ls-ref manifest, as the Reference-FMUs carry one
                # replace atomically: a process using the old FMU never reads a half-written zip;
                # the temporary name is unique, so concurrent builds do not clobber each other
                with atomic_file(fmu_path(kind, out, registry, fmi)) as part:
                    shutil.copyfile(built, part)
        stamp_file.write_text(stamp)
    return [inspect_fmu(kind, fmu_path(kind, out, registry, fmi)) for fmi, kind in targets]


def _build_natives(tmp: Path) -> dict[str, dict[str, Path]]:
    """The runtime for each FMI version and each platform this machine has a compiler for
    ({fmi: {platform: library}}); says on stderr which platforms keep pythonfmu's binary."""
    from concurrent.futures import ThreadPoolExecutor

    natives: dict[str, dict[str, Path]] = {fmi: {} for fmi in FMI_VERSIONS}
    jobs = [(platform, fmi) for platform in runtime.PLATFORMS for fmi in FMI_VERSIONS]
    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:  # one compiler process each
        built = list(pool.map(lambda job: runtime.build(tmp / f"runtime{job[1][0]}-{job[0]}", job[1], job[0]), jobs))
    for (platform, fmi), native in zip(jobs, built):
        if native.path is not None:
            natives[fmi][platform] = native.path
            continue
        upstream = "pythonfmu" if fmi == "2.0" else "pythonfmu3"
        consequence = ("which C hosts can load only with libpython preloaded (see `mwip-fmi doctor`)"
                       if platform == "linux64" else "which finalises Python at unload and turns every "
                       "exception into Fatal: install mingw-w64 and rebuild")
        print(f"mwip-fmi build: warning: the native FMI {fmi} runtime for {platform} was not built "
              f"({native.note}); the FMI {fmi} FMUs carry {upstream}'s {platform} binary, {consequence}",
              file=sys.stderr)
    return natives


def _build_one(fmi: str, kind: str, scripts: Path, project_files: list[Path],
               registry: "Registry | None") -> Path:
    """Write the slave script of ``kind`` for FMI ``fmi`` and build it; the FMU's path."""
    if fmi == "2.0":
        from pythonfmu.builder import FmuBuilder

        flags = dict(canGetAndSetFMUstate=True, canSerializeFMUstate=True)
    else:
        from pythonfmu3.builder import FmuBuilder

        flags = dict(canGetAndSetFMUState=True, canSerializeFMUState=True, canHandleVariableCommunicationStepSize=True)
    script = scripts / SCRIPTS[fmi][0].format(kind=kind)
    script.write_text(slave_script(kind, registry, fmi))
    try:
        built = FmuBuilder.build_FMU(script, dest=scripts.parent / fmi, project_files=project_files, **flags)
    finally:
        # the builder imported the slave, its bases and the core from folders that are gone now
        cid = core_id(registry)
        for name in [m for m in sys.modules if m == cid or m.startswith(cid + ".")]:
            del sys.modules[name]
        for name in (script.stem, "mwip_fmu_base", "mwip_fmu3_base", "mwip_fmu_common"):
            sys.modules.pop(name, None)
        while str(scripts) in sys.path:  # pythonfmu leaves the script folder on sys.path
            sys.path.remove(str(scripts))
    return Path(built)


SSP_SRC = ROOT / "ssp" if IN_REPOSITORY else None
"""The repository's SSP sources (regenerated by every build); None in an installed wheel."""


def ssp_sources(out: Path) -> Path:
    """Where a build writes the SSP sources: the repository's ssp/, or out/ssp_sources for an
    installed wheel (never into site-packages)."""
    return SSP_SRC if SSP_SRC is not None else Path(out) / "ssp_sources"


def ssp_path(system: str, out: Path = DEFAULT_OUT, fmi: str = "2.0") -> Path:
    """Where ``build`` puts the SSP archive of ``system`` (``plant_<kind>``) with the FMI ``fmi``
    FMUs: ``<system>.ssp`` for FMI 2.0, ``<system>_fmi3.ssp`` for FMI 3.0."""
    _check_version(fmi)
    return Path(out) / "ssp" / (f"{system}.ssp" if fmi == "2.0" else f"{system}_fmi3.ssp")


@dataclass
class SspInfo(_Checked):
    path: Path
    n_components: int
    n_connections: int
    size: int
    problems: list[str]
    fmi_version: str = "2.0"


def build_ssps(out: Path = DEFAULT_OUT, registry: "Registry | None" = None,
               sources: Path | None = None) -> list[SspInfo]:
    """Regenerate the SSP sources in ``sources`` (default: `ssp_sources()`) from the core, pack each
    system with the FMUs of each FMI version (the same SSD: SSP 1.0 types the connectors
    Real, which stands for FMI 3.0 Float64 too), validate it.

    Parameters
    ----------
    out
        The build folder whose ``fmus/`` holds the FMUs; the archives go to ``out/ssp``.
    registry
        The controllers (default: the package's): one system ``plant_<kind>`` each.
    sources
        Where the ``.ssd`` and ``.ssv`` sources are written (default: the repository's ``ssp/``,
        or a folder of the build outside a checkout).

    Returns
    -------
    list of SspInfo
        One per archive: its path and its validation problems.

    Examples
    --------
    Not run by the tests (it writes ``build/ssp``; ``mwip-fmi build`` runs it):

    >>> from pathlib import Path
    >>> from mwip_fmi.fmu.build import build_ssps
    >>> infos = build_ssps(Path("build"))  # doctest: +SKIP
    >>> all(i.ok for i in infos), "plant_smc2.ssp" in {i.path.name for i in infos}  # doctest: +SKIP
    (True, True)
    """
    from fmpy.ssp.ssd import read_ssd

    from ..cosim.errors import SSPError
    from ..cosim.ssp import read_system
    from ..cosim.writer import pack
    from .systems import generate_sources, systems

    sources = Path(sources) if sources is not None else ssp_sources(Path(out))
    generate_sources(sources, registry)
    infos = []
    for fmi in FMI_VERSIONS:
        for system in systems(registry):
            path = ssp_path(system, out, fmi)
            problems: list[str] = []
            n_comp = n_conn = 0
            try:
                pack(Path(sources) / f"{system}.ssd", fmu_dir(out, fmi), path)
                read_ssd(str(path), validate=True)  # fmpy's own schema check
                desc = read_system(path)
                n_comp, n_conn = len(desc.components), len(desc.connections)
                desc.workdir.cleanup()
            except (SSPError, Exception) as e:  # report every problem in the table, never half-silently
                problems.append(str(e))
            infos.append(SspInfo(path, n_comp, n_conn, path.stat().st_size if path.exists() else 0, problems,
                                 fmi))
    return infos


def ssp_table(infos: list[SspInfo]) -> str:
    rows = [(i.path.name, i.fmi_version, str(i.n_components), str(i.n_connections), f"{i.size / 1024:.0f}",
             "OK (schema + consistency)" if i.ok else f"{len(i.problems)} problem(s)") for i in infos]
    return _table(("SSP", "FMI", "components", "connections", "size (kB)", "validation"), rows, infos)


def _table(header: tuple[str, ...], rows: list[tuple[str, ...]], infos: list) -> str:
    """Aligned columns, then each problem on its own line under the table."""
    rows = [header, *rows]
    widths = [max(len(r[c]) for r in rows) for c in range(len(header))]
    lines = ["  ".join(v.ljust(w) for v, w in zip(r, widths)).rstrip() for r in rows]
    for i in infos:
        lines += [f"  {i.path.name}: {p}" for p in i.problems]
    return "\n".join(lines)


def inspect_fmu(kind: str, path: Path) -> FmuInfo:
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    problems = validate_fmu(str(path))
    md = read_model_description(str(path), validate=False)
    kinds = runtime.binary_kinds(path)
    return FmuInfo(kind, path, md.fmiVersion, len(md.modelVariables), path.stat().st_size, problems,
                   kinds["linux64"], kinds)


def binary_label(kind: str) -> str:
    """Short name of an FMU's binary (one platform's) for tables."""
    return "mwip-fmi runtime" if runtime.is_native(kind) else kind.split(" (")[0]


def table(infos: list[FmuInfo]) -> str:
    rows = [(str(Path(i.path.parent.name if i.fmi_version != "2.0" else "") / i.path.name), i.fmi_version,
             str(i.n_variables), f"{i.size / 1024:.0f}",
             *(binary_label(i.binaries.get(p, "none")) for p in runtime.PLATFORMS),
             "OK (0 problems)" if i.ok else f"{len(i.problems)} problem(s)") for i in infos]
    return _table(("FMU", "FMI", "variables", "size (kB)", *(f"{p} binary" for p in runtime.PLATFORMS),
                   "validation"), rows, infos)


def bundled_core(path: Path) -> str:
    """Core id inside a built FMU (to check which core it carries)."""
    with zipfile.ZipFile(path) as z:
        return z.read("resources/mwip_core_id.txt").decode().strip()


def source_imports() -> list[str]:
    """Imports of the sources the build bundles (when no built FMU is at hand)."""
    from .inspect import external_imports, top_imports

    names: set[str] = set()
    files = [PACKAGE / rel for rel in core_files()] + sorted(FMU_SRC.glob("*.py"))
    for f in files:
        names |= top_imports(f.read_text(encoding="utf-8"))
    bundled = {"pythonfmu", "mwip_fmi"} | {f.stem for f in FMU_SRC.glob("*.py")}
    return external_imports(names, bundled)


def default_fmus() -> list[Path]:
    """The FMUs ``mwip-fmi build`` makes (every FMI version), when they exist."""
    return [p for fmi in FMI_VERSIONS for p in (fmu_path(k, fmi=fmi) for k in slaves()) if p.exists()]
