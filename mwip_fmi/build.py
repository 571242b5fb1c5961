"""Build every FMU with pythonfmu (FMI 2.0) and pythonfmu3 (FMI 3.0), bundle the core,
validate with fmpy.

Used by ``python build_fmu.py`` and ``mwip-fmi build``.  Rebuilding is skipped when
no source changed (a hash stamp beside the FMUs); validation always runs.  Both
versions come from the same core and interface tables; the FMI 3.0 slave scripts are
generated from the FMI 2.0 ones, so every model in :data:`SLAVES` gets both.
"""
from __future__ import annotations

import ast
import hashlib
import shutil
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = Path(__file__).resolve().parent
FMU_SRC = ROOT / "fmu_src"
DEFAULT_OUT = ROOT / "build"

CORE_ROOTS = ("fmu/glue.py", "fmu/glue3.py")
"""Where an FMU enters the core (FMI 2.0 and 3.0 bindings); :func:`core_files` follows the
imports from there."""
SLAVES = {"plant": "MwipPlant", "smc1": "MwipSMC1", "smc2": "MwipSMC2", "lqr": "MwipLQR"}
FMI_VERSIONS = ("2.0", "3.0")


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
                        todo.append(candidate)
                        break
    return tuple(sorted(seen))


def core_id() -> str:
    """Module name of the bundled core: ``mwip_core_`` + hash of its sources."""
    h = hashlib.sha256()
    for rel in core_files():
        h.update(rel.encode())
        h.update((PACKAGE / rel).read_bytes())
    return "mwip_core_" + h.hexdigest()[:12]


def _stamp() -> str:
    import pythonfmu
    import pythonfmu3

    h = hashlib.sha256(core_id().encode())
    for f in sorted(FMU_SRC.glob("*.py")) + [Path(__file__)]:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    h.update(pythonfmu.__version__.encode())
    h.update(pythonfmu3.__version__.encode())
    return h.hexdigest()


def fmu_dir(out: Path = DEFAULT_OUT, fmi: str = "2.0") -> Path:
    """The FMI 2.0 FMUs are in ``out/fmus``, the FMI 3.0 ones in ``out/fmus/fmi3``."""
    _check_version(fmi)
    return Path(out) / "fmus" if fmi == "2.0" else Path(out) / "fmus" / "fmi3"


def fmu_path(kind: str, out: Path = DEFAULT_OUT, fmi: str = "2.0") -> Path:
    """Where ``build`` puts the FMI ``fmi`` FMU of ``kind`` (plant, smc1, smc2, lqr)."""
    return fmu_dir(out, fmi) / f"{SLAVES[kind]}.fmu"


def _check_version(fmi: str) -> None:
    if fmi not in FMI_VERSIONS:
        raise ValueError(f"FMI version {fmi!r} is not one of {', '.join(FMI_VERSIONS)}")


def _stage_core(stage: Path) -> list[Path]:
    cid = core_id()
    stage.mkdir(parents=True, exist_ok=True)
    for rel in core_files():
        dst = stage / cid / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(PACKAGE / rel, dst)
    (stage / "mwip_core_id.txt").write_text(cid + "\n")
    return [stage / cid, stage / "mwip_core_id.txt", FMU_SRC / "mwip_fmu_common.py"]


def fmi3_script(kind: str, folder: Path) -> Path:
    """Write the pythonfmu3 slave script of ``kind`` into ``folder``: the class name and
    description of the FMI 2.0 slave in ``fmu_src/``, over the FMI 3.0 base."""
    script = FMU_SRC / f"mwip_{kind}_fmu.py"
    tree = ast.parse(script.read_text())
    cls = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == SLAVES[kind])
    description = next(ast.literal_eval(a.value) for a in cls.body if isinstance(a, ast.Assign)
                       and any(getattr(t, "id", "") == "description" for t in a.targets))
    path = Path(folder) / f"mwip_{kind}_fmu3.py"
    path.write_text(
        f'"""pythonfmu3 slave (written by mwip_fmi.build from {script.name}): {description}"""\n'
        "# pythonfmu3 finds the slave class by a regex on the name of its base class,\n"
        "# so the shared base is imported as Fmi3Slave.\n"
        "from mwip_fmu3_base import MwipSlave3 as Fmi3Slave\n\n\n"
        f"class {cls.name}(Fmi3Slave):\n    kind = {kind!r}\n    description = {description!r}\n")
    return path


def _build_one(fmi: str, kind: str, stage: Path, project_files: list[Path], out: Path) -> None:
    from .output import atomic_file

    if fmi == "2.0":
        from pythonfmu.builder import FmuBuilder

        script = FMU_SRC / f"mwip_{kind}_fmu.py"
        files, flags = [*project_files, FMU_SRC / "mwip_fmu_base.py"], dict(
            canGetAndSetFMUstate=True, canSerializeFMUstate=True)
    else:
        from pythonfmu3.builder import FmuBuilder

        script = fmi3_script(kind, stage)
        files, flags = [*project_files, FMU_SRC / "mwip_fmu3_base.py"], dict(
            canGetAndSetFMUState=True, canSerializeFMUState=True,
            canHandleVariableCommunicationStepSize=True)
    target = fmu_path(kind, out, fmi)
    built = FmuBuilder.build_FMU(script, dest=stage / fmi / target.name, project_files=files, **flags)
    # the builder imported the slave, its base and the core from a folder that is gone now
    cid = core_id()
    for name in [m for m in sys.modules if m == cid or m.startswith(cid + ".")]:
        del sys.modules[name]
    for name in (script.stem, "mwip_fmu_base", "mwip_fmu3_base", "mwip_fmu_common"):
        sys.modules.pop(name, None)
    # replace atomically: a process using the old FMU never reads a half-written zip;
    # the temporary name is unique, so concurrent builds do not clobber each other
    with atomic_file(target) as part:
        shutil.copyfile(built, part)


def build_fmus(out: Path = DEFAULT_OUT, force: bool = False) -> list[FmuInfo]:
    """Build (if needed) and validate all FMUs: FMI 2.0 into ``out/fmus``, FMI 3.0 into
    ``out/fmus/fmi3``; the FMI 2.0 ones first."""
    for fmi in FMI_VERSIONS:
        fmu_dir(out, fmi).mkdir(parents=True, exist_ok=True)
    stamp_file = fmu_dir(out) / ".stamp"
    stamp = _stamp()
    targets = [(fmi, kind) for fmi in FMI_VERSIONS for kind in SLAVES]
    fresh = (not force and stamp_file.exists() and stamp_file.read_text() == stamp
             and all(fmu_path(k, out, fmi).exists() for fmi, k in targets))
    if not fresh:
        stamp_file.unlink(missing_ok=True)
        with tempfile.TemporaryDirectory(prefix="mwip_stage_") as tmp:
            project_files = _stage_core(Path(tmp) / "core")
            for fmi, kind in targets:
                _build_one(fmi, kind, Path(tmp), project_files, out)
        stamp_file.write_text(stamp)
    return [inspect_fmu(kind, fmu_path(kind, out, fmi)) for fmi, kind in targets]


SSP_SRC = ROOT / "ssp"


def ssp_path(system: str, out: Path = DEFAULT_OUT, fmi: str = "2.0") -> Path:
    """Where ``build`` puts the SSP archive of ``system`` (plant_smc1, plant_smc2, plant_lqr)
    with the FMI ``fmi`` FMUs: ``<system>.ssp`` for FMI 2.0, ``<system>_fmi3.ssp`` for 3.0."""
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


def build_ssps(out: Path = DEFAULT_OUT) -> list[SspInfo]:
    """Regenerate ``ssp/`` from the core, pack each system with the FMUs of each FMI
    version (the same SSD: SSP 1.0 connectors are typed Real for FMI 3.0 Float64 too),
    validate it."""
    from fmpy.ssp.ssd import read_ssd

    from .cosim.errors import SSPError
    from .cosim.generate import SYSTEMS, generate_sources, pack
    from .cosim.ssp import read_system

    generate_sources(SSP_SRC)
    infos = []
    for fmi in FMI_VERSIONS:
        for system in SYSTEMS:
            path = ssp_path(system, out, fmi)
            problems: list[str] = []
            n_comp = n_conn = 0
            try:
                pack(SSP_SRC / f"{system}.ssd", fmu_dir(out, fmi), path)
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
    return FmuInfo(kind, path, md.fmiVersion, len(md.modelVariables), path.stat().st_size, problems)


def table(infos: list[FmuInfo]) -> str:
    rows = [(str(Path(i.path.parent.name if i.fmi_version != "2.0" else "") / i.path.name), i.fmi_version, str(i.n_variables), f"{i.size / 1024:.0f}",
             "OK (0 problems)" if i.ok else f"{len(i.problems)} problem(s)") for i in infos]
    return _table(("FMU", "FMI", "variables", "size (kB)", "validation"), rows, infos)


def bundled_core(path: Path) -> str:
    """Core id inside a built FMU (to check which core it carries)."""
    with zipfile.ZipFile(path) as z:
        return z.read("resources/mwip_core_id.txt").decode().strip()
