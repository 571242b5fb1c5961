"""Cross-validation of the FMUs against the Modelica reference package ``modelica/MWIP``.

The Modelica package is compiled and simulated with rumoca (a Modelica compiler in Rust
with a Python API, ``pip install rumoca``); everything else here is numpy and the
project's own fmpy master.  Three comparisons:

* :func:`compile_all`: every model and block of ``modelica/`` compiles (balanced DAE).
* :func:`open_loop`: the plant FMU and ``MWIP.Examples.OpenLoop`` under the same
  piecewise-constant torque.  The torque levels change only at communication points,
  so the FMU's zero-order hold is exact and the two results differ by integration
  error only: the difference follows the Modelica solver tolerance.
* :func:`closed_loop`: the continuous-time Modelica SMC1/SMC2/LQR loops against the FMU
  co-simulation, whose controller samples the plant every ``h`` and holds tau.  The
  sample and hold makes the difference O(h); it is measured for several ``h`` and
  checked three ways (first-order ratio, Richardson limit, bound at h = 1 ms).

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
