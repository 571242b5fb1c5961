"""Build every FMU with pythonfmu, bundle the core, put in the native runtime, validate with fmpy.

Used by ``python build_fmu.py`` and ``mwip-fmi build``.  Rebuilding is skipped when
no source changed (a hash stamp beside the FMUs); validation always runs.  The linux64
binary is this project's runtime (:mod:`mwip_fmi.runtime`), compiled here with the
system C compiler; without one the FMUs keep pythonfmu's binary, with a warning.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

from . import runtime

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = Path(__file__).resolve().parent
FMU_SRC = ROOT / "fmu_src"
DEFAULT_OUT = ROOT / "build"

# The modules an FMU needs at run time (the core and the FMI glue), relative to PACKAGE.
CORE_FILES = ("__init__.py", "params.py", "dynamics.py", "equilibria.py", "disturbances.py",
              "plant.py", "controllers/__init__.py", "controllers/base.py", "controllers/smc1.py",
              "controllers/smc2.py", "controllers/lqr.py", "fmu/__init__.py", "fmu/interface.py",
              "fmu/units.py", "fmu/models.py", "fmu/glue.py")
SLAVES = {"plant": "MwipPlant", "smc1": "MwipSMC1", "smc2": "MwipSMC2", "lqr": "MwipLQR"}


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


def core_id() -> str:
    """Module name of the bundled core: ``mwip_core_`` + hash of its sources."""
    h = hashlib.sha256()
    for rel in CORE_FILES:
        h.update(rel.encode())
        h.update((PACKAGE / rel).read_bytes())
    return "mwip_core_" + h.hexdigest()[:12]


def _stamp() -> str:
    import pythonfmu

    h = hashlib.sha256(core_id().encode())
    for f in sorted(FMU_SRC.glob("*.py")) + [Path(__file__)]:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    h.update(pythonfmu.__version__.encode())
    # a new runtime, or a compiler that appeared or went away, means a rebuild
    h.update(f"{runtime.runtime_id()} {runtime.compiler()} {sys.executable}".encode())
    return h.hexdigest()


def fmu_dir(out: Path = DEFAULT_OUT) -> Path:
    return Path(out) / "fmus"


def fmu_path(kind: str, out: Path = DEFAULT_OUT) -> Path:
    """Where ``build`` puts the FMU of ``kind`` (plant, smc1, smc2, lqr)."""
    return fmu_dir(out) / f"{SLAVES[kind]}.fmu"


def _stage_core(stage: Path) -> list[Path]:
    cid = core_id()
    stage.mkdir(parents=True, exist_ok=True)
    for rel in CORE_FILES:
        dst = stage / cid / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(PACKAGE / rel, dst)
    (stage / "mwip_core_id.txt").write_text(cid + "\n")
    return [stage / cid, stage / "mwip_core_id.txt", FMU_SRC / "mwip_fmu_base.py"]


def build_fmus(out: Path = DEFAULT_OUT, force: bool = False) -> list[FmuInfo]:
    """Build (if needed) and validate all FMUs into ``out/fmus``."""
    from pythonfmu.builder import FmuBuilder

    dest = fmu_dir(out)
    dest.mkdir(parents=True, exist_ok=True)
    stamp_file = dest / ".stamp"
    stamp = _stamp()
    fresh = (not force and stamp_file.exists() and stamp_file.read_text() == stamp
             and all(fmu_path(k, out).exists() for k in SLAVES))
    if not fresh:
        stamp_file.unlink(missing_ok=True)
        with tempfile.TemporaryDirectory(prefix="mwip_stage_") as tmp:
            project_files = _stage_core(Path(tmp) / "core")
            native = runtime.build(Path(tmp) / "runtime")
            if native.path is None:
                print(f"mwip-fmi build: warning: the native runtime was not built ({native.note}); the FMUs "
                      "carry pythonfmu's linux64 binary, which C hosts can load only with libpython preloaded "
                      "(see `mwip-fmi doctor`)", file=sys.stderr)
            requires = runtime_requires()
            for kind in SLAVES:
                script = FMU_SRC / f"mwip_{kind}_fmu.py"
                built = FmuBuilder.build_FMU(script, dest=Path(tmp) / fmu_path(kind, out).name,
                                             project_files=project_files, canGetAndSetFMUstate=True,
                                             canSerializeFMUstate=True)
                sys.modules.pop(script.stem, None)
                if native.path is not None:
                    runtime.install(Path(built), native.path, SLAVES[kind], runtime.record(SLAVES[kind], requires))
                # replace atomically: a process using the old FMU never reads a half-written zip
                shutil.move(str(built), str(fmu_path(kind, out)) + ".part")
                os.replace(str(fmu_path(kind, out)) + ".part", fmu_path(kind, out))
        stamp_file.write_text(stamp)
    return [inspect_fmu(kind, fmu_path(kind, out)) for kind in SLAVES]


def runtime_requires() -> list[str]:
    """The modules the bundled sources import at module level (what an FMU cannot start without)."""
    from .doctor import source_imports

    return source_imports(module_level=True)


SSP_SRC = ROOT / "ssp"


def ssp_path(system: str, out: Path = DEFAULT_OUT) -> Path:
    """Where ``build`` puts the SSP archive of ``system`` (plant_smc1, plant_smc2, plant_lqr)."""
    return Path(out) / "ssp" / f"{system}.ssp"


@dataclass
class SspInfo(_Checked):
    path: Path
    n_components: int
    n_connections: int
    size: int
    problems: list[str]


def build_ssps(out: Path = DEFAULT_OUT) -> list[SspInfo]:
    """Regenerate ``ssp/`` from the core, pack each system with the FMUs, validate it."""
    from fmpy.ssp.ssd import read_ssd

    from .cosim.errors import SSPError
    from .cosim.generate import SYSTEMS, generate_sources, pack
    from .cosim.ssp import read_system

    generate_sources(SSP_SRC)
    infos = []
    for system in SYSTEMS:
        path = ssp_path(system, out)
        problems: list[str] = []
        n_comp = n_conn = 0
        try:
            pack(SSP_SRC / f"{system}.ssd", fmu_dir(out), path)
            read_ssd(str(path), validate=True)  # fmpy's own schema check
            desc = read_system(path)
            n_comp, n_conn = len(desc.components), len(desc.connections)
            desc.workdir.cleanup()
        except (SSPError, Exception) as e:  # report every problem in the table, never half-silently
            problems.append(str(e))
        infos.append(SspInfo(path, n_comp, n_conn, path.stat().st_size if path.exists() else 0, problems))
    return infos


def ssp_table(infos: list[SspInfo]) -> str:
    rows = [(i.path.name, str(i.n_components), str(i.n_connections), f"{i.size / 1024:.0f}",
             "OK (schema + consistency)" if i.ok else f"{len(i.problems)} problem(s)") for i in infos]
    return _table(("SSP", "components", "connections", "size (kB)", "validation"), rows, infos)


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
    return FmuInfo(kind, path, md.fmiVersion, len(md.modelVariables), path.stat().st_size, problems,
                   runtime.binary_kind(path))


def binary_label(kind: str) -> str:
    """Short name of an FMU's linux64 binary for tables."""
    return "mwip-fmi runtime" if runtime.is_native(kind) else kind.split(" (")[0]


def table(infos: list[FmuInfo]) -> str:
    rows = [(i.path.name, i.fmi_version, str(i.n_variables), f"{i.size / 1024:.0f}", binary_label(i.binary),
             "OK (0 problems)" if i.ok else f"{len(i.problems)} problem(s)") for i in infos]
    return _table(("FMU", "FMI", "variables", "size (kB)", "linux64 binary", "validation"), rows, infos)


def bundled_core(path: Path) -> str:
    """Core id inside a built FMU (to check which core it carries)."""
    with zipfile.ZipFile(path) as z:
        return z.read("resources/mwip_core_id.txt").decode().strip()
