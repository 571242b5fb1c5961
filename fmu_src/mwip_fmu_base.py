"""Shared base of the mwip-fmi pythonfmu slaves: load the bundled core, delegate to it.

The core is copied into ``resources/<core id>/`` by ``build_fmu.py``; the id carries a
hash of its sources, so FMUs built from the same core share one module in a process,
while FMUs from different builds never run each other's code (pythonfmu #228) nor an
``mwip_fmi`` package the host may have installed.  This module holds no physics and
no build-specific code, so sharing it between FMUs in one process is harmless.
"""
import importlib
import importlib.util
import json
import sys
from pathlib import Path

from pythonfmu import Fmi2Slave
from pythonfmu.default_experiment import DefaultExperiment


_PINNED = []


def pin_module_globals(namespace):
    """Keep one more reference to a slave script's globals; call it from the script's top level.

    pythonfmu 0.7's loader re-executes the slave script at every instantiation with the
    module's globals and then releases one reference to that dict that it never took.
    A script without functions of its own then loses its globals at the second instance
    (a crash). One reference per execution balances the extra release.
    """
    _PINNED.append(namespace)


def load_core(resources):
    """The core package bundled in the FMU's ``resources`` folder."""
    folder = Path(resources)
    name = (folder / "mwip_core_id.txt").read_text().strip()
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(
            name, folder / name / "__init__.py", submodule_search_locations=[str(folder / name)])
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return importlib.import_module(name + ".fmu.glue")


class MwipSlave(Fmi2Slave):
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

    def exit_initialization_mode(self):
        # an Fmi2Status.error return is fmi2Error with the native runtime (pythonfmu's ignores it)
        return self._glue.initialize(self, self._model, self._start_time)

    def do_step(self, current_time, step_size):
        return self._glue.do_step(self, self._model, current_time, step_size)

    def terminate(self):
        self._glue.terminate(self, self._model)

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

    def _get_fmu_state(self):
        return self._glue.get_state(self, self._model)

    def _set_fmu_state(self, state):
        return self._glue.set_state(self, self._model, state)

    @staticmethod
    def _fmu_state_from_bytes(state):
        """Never raises (pythonfmu makes any exception fmi2Fatal): bytes that are not a state
        become a marker that ``_set_fmu_state`` refuses with a logged error."""
        try:
            obj = json.loads(bytes(state).decode("utf-8"))
        except (ValueError, RecursionError, TypeError, MemoryError) as e:
            return {"__unusable__": f"the serialized state is not valid ({type(e).__name__}: {str(e)[:200]})"}
        return obj if isinstance(obj, dict) else {"__unusable__": "the serialized state is not a JSON object"}

    def to_xml(self, model_options=dict()):
        return self._glue.complete_model_description(super().to_xml(model_options), self._model)
