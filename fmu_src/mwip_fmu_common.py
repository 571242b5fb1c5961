"""What the FMI 2.0 and 3.0 slave bases share: loading the bundled core, forwarding to it.

The core is copied into ``resources/<core id>/`` by ``build_fmu.py``; the id carries a
hash of its sources, so FMUs built from the same core share one module in a process,
while FMUs from different builds never run each other's code (pythonfmu #228) nor an
``mwip_fmi`` package the host may have installed.  No FMI library is imported here.
"""
import importlib
import importlib.util
import json
import sys
from pathlib import Path

GLUES = ("glue", "glue3")  # the FMI 2.0 and FMI 3.0 bindings in the core's fmu package


def load_core(resources, glue="glue"):
    """The module ``fmu.<glue>`` of the core package bundled in ``resources``."""
    folder = Path(resources)
    name = (folder / "mwip_core_id.txt").read_text().strip()
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(
            name, folder / name / "__init__.py", submodule_search_locations=[str(folder / name)])
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
        # both bindings now: a host may free (and delete) this FMU's folder before an FMU of
        # the other FMI version with the same core needs the other one; neither imports an
        # FMI library at module level
        for g in GLUES:
            importlib.import_module(f"{name}.fmu.{g}")
    return sys.modules[f"{name}.fmu.{glue}"]


class Delegate:
    """The FMI calls both slave bases forward to the core's glue unchanged (a mixin before
    ``Fmi2Slave`` / ``Fmi3Slave``; needs ``_glue``, ``_model`` and ``_start_time``)."""

    def exit_initialization_mode(self):
        # an error status becomes fmiXError with the native runtime (pythonfmu's and pythonfmu3's
        # libraries ignore it; the message is logged either way)
        return self._glue.initialize(self, self._model, self._start_time)

    def do_step(self, current_time, step_size):
        return self._glue.do_step(self, self._model, current_time, step_size)

    def terminate(self):
        self._glue.terminate(self, self._model)

    def _get_fmu_state(self):
        return self._glue.get_state(self, self._model)

    def _set_fmu_state(self, state):
        return self._glue.set_state(self, self._model, state)

    @staticmethod
    def _fmu_state_from_bytes(state):
        """Never raises (pythonfmu and pythonfmu3 make any exception fatal): bytes that are not
        a state become a marker that ``_set_fmu_state`` refuses with a logged error."""
        try:
            obj = json.loads(bytes(state).decode("utf-8"))
        except (ValueError, RecursionError, TypeError, MemoryError) as e:
            return {"__unusable__": f"the serialized state is not valid ({type(e).__name__}: {str(e)[:200]})"}
        return obj if isinstance(obj, dict) else {"__unusable__": "the serialized state is not a JSON object"}

    def to_xml(self, model_options=dict()):
        return self._glue.complete_model_description(super().to_xml(model_options), self._model)
