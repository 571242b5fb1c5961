"""What the report's FMU runs need built first: the FMUs and SSP archives, built where stale and
validated (shared by ``mwip-fmi reproduce`` and ``mwip-fmi feasibility``'s FMU recheck)."""
from __future__ import annotations

from ..studies.engine import system_path
from .output import OutputError


def check_build(fmus: str, controllers: set[str]) -> None:
    """Build what is stale and validate it: the pythonfmu FMUs and their SSPs, and with ``fmus =
    standalone`` the standalone FMUs (made from those) and their SSPs; an error names what is missing."""
    from ..fmu.build import build_fmus, build_ssps

    if not (all(i.ok for i in build_fmus()) and all(i.ok for i in build_ssps())):
        raise OutputError("the FMUs or SSP archives do not validate (see the tables above); "
                          "fix the build, then run `python build_fmu.py`")
    if fmus != "standalone":
        return
    from ..fmu.build import DEFAULT_OUT
    from ..fmu.interface import PLANT
    from ..fmu.standalone import build_ssps as build_standalone_ssps
    from ..fmu.standalone import build_standalone

    alone = build_standalone(DEFAULT_OUT)
    bad = [i for i in alone if i.fmi_version == "2.0" and not i.ok and i.kind in controllers | {PLANT}]
    used = {system_path(c, fmus) for c in controllers}
    ssps = [i for i in build_standalone_ssps(DEFAULT_OUT, alone) if i.path in used]
    missing = sorted(str(p) for p in used if not p.exists())
    if bad or missing or not all(i.ok for i in ssps):
        why = "; ".join([*(f"{i.kind}: {i.note or '; '.join(i.problems)}" for i in bad),
                         *(f"missing {m}" for m in missing)]) or "an SSP archive does not validate"
        raise OutputError(f"the standalone FMUs or their SSP archives are not usable ({why}); fix the build "
                          "(`python build_fmu.py`), or run the pythonfmu FMUs: `mwip-fmi reproduce --fmus pythonfmu`")
