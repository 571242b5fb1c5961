"""FMI glue shared by every slave in ``fmu_src/``.

``interface`` is pure data (variables of each FMU, generated from
:data:`mwip_fmi.params.SPECS`); ``models`` holds the step logic over the core;
``glue`` binds both to a pythonfmu slave and is the only module that imports
pythonfmu.
"""
