"""``python -m mwip_fmi.modelica [--out DIR]``: the same as ``mwip-fmi compare-modelica``."""
from .report import main

raise SystemExit(main())
