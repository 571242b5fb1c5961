"""Cross-validation of the FMUs against the Modelica reference package ``modelica/MWIP``.

The Modelica package is compiled and simulated with rumoca (a Modelica compiler in Rust
with a Python API, ``pip install rumoca``); everything else here is numpy and the
project's own fmpy master.  Three comparisons:

* :func:`compile_all`: every model and block of ``modelica/`` compiles (balanced DAE);
* :func:`open_loop` and :func:`closed_loop`: the plant FMU, and the FMU co-simulation of each
  loop, against the Modelica models (see :mod:`.compare` for what is compared and why).

:func:`compare_modelica` runs all of it and writes an overlay plot, a convergence plot
and a table (markdown + CSV); :func:`register_cli` adds ``mwip-fmi compare-modelica``.
rumoca is imported lazily, so importing this package never requires it.

Three parts: :mod:`.compiler` (the package and rumoca), :mod:`.compare` (open and closed
loop, with the stated tolerances) and :mod:`.report` (files, plots, command line).
"""
from .compare import *  # noqa: F401,F403
from .compare import _deg, _number, _on  # noqa: F401
from .compiler import *  # noqa: F401,F403
from .compiler import _on_grid, _rumoca, _strip_comments  # noqa: F401
from .report import *  # noqa: F401,F403
from .report import _cli, _numbers, _rows  # noqa: F401
