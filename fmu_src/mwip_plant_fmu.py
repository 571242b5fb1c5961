"""pythonfmu slave: MWIP plant of Huang et al. (2010), eq. (1): actual body, slope, Table III disturbances."""
# pythonfmu loaders before 0.7 find the slave class with the regex "class X(Fmi2Slave):",
# so the shared base is imported under that name.
from mwip_fmu_base import MwipSlave as Fmi2Slave, pin_module_globals

pin_module_globals(globals())  # works around a reference-count bug of pythonfmu 0.7's loader


class MwipPlant(Fmi2Slave):
    kind = "plant"
    description = "MWIP plant of Huang et al. (2010), eq. (1): actual body, slope, Table III disturbances"
