"""pythonfmu slave: LQR baseline on the linearised nominal MWIP (Huang et al. 2010, Section V)."""
# pythonfmu loaders before 0.7 find the slave class with the regex "class X(Fmi2Slave):",
# so the shared base is imported under that name.
from mwip_fmu_base import MwipSlave as Fmi2Slave, pin_module_globals

pin_module_globals(globals())  # works around a reference-count bug of pythonfmu 0.7's loader


class MwipLQR(Fmi2Slave):
    kind = "lqr"
    description = "LQR baseline on the linearised nominal MWIP (Huang et al. 2010, Section V)"
