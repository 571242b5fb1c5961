"""Shared base of the mwip-fmi pythonfmu3 (FMI 3.0) slaves: load the bundled core, delegate to it.

The FMI 3.0 twin of :mod:`mwip_fmu_base`: the same core, models and interface tables,
bound by the core's ``fmu.glue3``.  The build writes one slave script per FMU
(``mwip_<kind>_fmu3.py``, a subclass naming its ``kind``) for every kind it builds, so
each registered controller gets an FMI 3.0 variant.  No physics and no build-specific code.
"""
from pythonfmu3 import Fmi3Slave

from mwip_fmu_common import Delegate, load_core


class MwipSlave3(Delegate, Fmi3Slave):
    """Forwards every FMI call to the core's ``fmu.glue3`` for the FMU ``kind``."""

    kind = ""
    description = ""
    fmi_api = "fmi3"  # how the glue names FMI functions in log messages

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        # Fmi3SlaveBase.__init__ resets these to None, so they are set per instance
        self.author, self.license, self.version = "mwip-fmi", "MIT", "0.1.0"
        self.description = type(self).description
        self._glue = load_core(self.resources, "glue3")
        self._model = self._glue.bind(self, self.kind)
        self._get_float64, self._set_float64 = self._glue.value_io(self, self._model, "Float64")
        self._get_int32, self._set_int32 = self._glue.value_io(self, self._model, "Int32")
        self._get_boolean, self._set_boolean = self._glue.value_io(self, self._model, "Boolean")
        self._start_time = 0.0  # pythonfmu3 0.3.4's library does not pass it on: see glue3.do_step
        self.start_known = False

    def setup_experiment(self, start_time):
        """Called by the native runtime's fmi3EnterInitializationMode with its startTime."""
        self._start_time = start_time
        self.start_known = True

    def get_float64(self, vrs):
        return self._get_float64(vrs)

    def get_int32(self, vrs):
        return self._get_int32(vrs)

    def get_boolean(self, vrs):
        return self._get_boolean(vrs)

    # pythonfmu3 0.3.4's library ignores a returned status; the message is logged either way
    def set_float64(self, vrs, values):
        return self._glue.set_values(self, self._model, self._set_float64, vrs, values)

    def set_int32(self, vrs, values):
        return self._glue.set_values(self, self._model, self._set_int32, vrs, values)

    def set_boolean(self, vrs, values):
        return self._glue.set_values(self, self._model, self._set_boolean, vrs, values)
