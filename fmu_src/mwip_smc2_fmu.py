"""pythonfmu slave: SMC2 sliding-mode velocity controller of Huang et al. (2010), eq. (32)-(38)."""
# pythonfmu loaders before 0.7 find the slave class with the regex "class X(Fmi2Slave):",
# so the shared base is imported under that name.
from mwip_fmu_base import MwipSlave as Fmi2Slave, pin_module_globals

pin_module_globals(globals())  # works around a reference-count bug of pythonfmu 0.7's loader


class MwipSMC2(Fmi2Slave):
    kind = "smc2"
    description = "SMC2 sliding-mode velocity controller of Huang et al. (2010), eq. (32)-(38)"
