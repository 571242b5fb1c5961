"""Shared base of the mwip-fmi pythonfmu (FMI 2.0) slaves: load the bundled core, delegate to it.

This module holds no physics and no build-specific code (the core is loaded by
:mod:`mwip_fmu_common`), so sharing it between FMUs in one process is harmless.
"""
from pythonfmu import Fmi2Slave
from pythonfmu.default_experiment import DefaultExperiment

from mwip_fmu_common import Delegate, load_core


_PINNED = []


def pin_module_globals(namespace):
    """Keep one more reference to a slave script's globals; call it from the script's top level.

    pythonfmu 0.7's loader re-executes the slave script at every instantiation with the
    module's globals and then releases one reference to that dict that it never took.
    A script without functions of its own then loses its globals at the second instance
    (a crash). One reference per execution balances the extra release.
    """
    _PINNED.append(namespace)


class MwipSlave(Delegate, Fmi2Slave):
    """Forwards every FMI call to the core's ``fmu.glue`` for the FMU ``kind``."""

    kind = ""
    author = "mwip-fmi"
    license = "MIT"
    version = "0.1.0"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=1e-3)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._glue = load_core(self.resources)
        self._model = self._glue.bind(self, self.kind)
        self._get_real, self._set_real = self._glue.value_io(self, self._model, "Real")
        self._get_integer, self._set_integer = self._glue.value_io(self, self._model, "Integer")
        self._get_boolean, self._set_boolean = self._glue.value_io(self, self._model, "Boolean")
        self._start_time = 0.0

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._start_time = start_time

    # a returned Fmi2Status reaches the host with the native runtime; pythonfmu's ignores it
    def get_real(self, vrs):
        return self._get_real(vrs)

    def get_integer(self, vrs):
        return self._get_integer(vrs)

    def get_boolean(self, vrs):
        return self._get_boolean(vrs)

    def set_real(self, vrs, values):
        return self._glue.set_values(self, self._model, self._set_real, vrs, values)

    def set_integer(self, vrs, values):
        return self._glue.set_values(self, self._model, self._set_integer, vrs, values)

    def set_boolean(self, vrs, values):
        return self._glue.set_values(self, self._model, self._set_boolean, vrs, values)
