import os
import shutil
import sys
import tempfile
import uuid
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))  # tests/helpers.py

# The installed pythonfmu packages, imported before any test runs a pythonfmu FMU in process: such
# an FMU puts its own bundled copy (in a temporary folder) first on sys.path, and a later
# `import pythonfmu` (helpers.with_pythonfmu_binary, helpers.venv_with) would get that copy, gone
# when the FMU is freed.  A serial run imported them by chance in the build; under pytest-xdist the
# build runs in one worker only.
import pythonfmu  # noqa: E402,F401
import pythonfmu3  # noqa: E402,F401

import helpers  # noqa: E402

# The suite's FMUs (build/) record this machine's Python, as `mwip-fmi build --record-python` does:
# the C-host tests check that the runtime finds it by itself.  tests/test_binaries.py builds the
# default, distributable FMUs (no record) apart and checks that no file of them names this machine.
os.environ.setdefault("MWIP_FMI_RECORD_PYTHON", "1")

_STATUS = {"code": 0}
_RUN: dict = {}
"""What the process that starts the run (pytest, or xdist's controller) made for it: the session
build's process ("build") and the compile cache's folder ("cache")."""

# The slow tier (`pytest -m "not slow"` leaves it out; CI and the README's command run it): a test
# that drives a foreign host or builds something large.  Marked here, so that a new test named
# for its host (test_..._under_wine, test_valgrind_...) or using the wine fixtures is slow
# without a marker of its own; any other test can say @pytest.mark.slow itself.
SLOW_MODULES = {
    "test_judges.py": "OMSimulator and Ecos",
    "test_runtime_sanitized.py": "the runtime under ASan/UBSan",
    "test_wheel.py": "builds and installs the wheel",
    "test_site.py": "builds the MkDocs site",
    "test_docs.py": "runs every documented command",
    "test_modelica.py": "compiles and simulates the Modelica models",
    "test_reproduce.py": "runs the paper's study",
    "test_binaries.py": "builds the distributable FMUs; win64 under wine",
}
# a host's name, or heavy work: worker processes and clusters, Ctrl-C of a running study, the
# numpy fallbacks of the compiled batch step
SLOW_WORDS = ("wine", "valgrind", "omsimulator", "sanitiz", "asan", "fmucheck", "fmusim", "libcosim", "ecos",
              "ctrl_c", "cluster", "scheduler", "glibc", "numpy]")
SLOW_FIXTURES = {"wine", "win_host"}


# -- the schedule (the README's command: two workers, `--dist loadfile --no-loadscope-reorder`) --
# The session build (python build_fmu.py, ~95 s of compiling) runs in a process of its own from
# the start (helpers.start_session_build); meanwhile the workers run the modules that never read
# build/.  Every other test waits for the build before its fixtures are made (pytest_runtest_setup
# below), so no module depends on an earlier one having built.  Within each group the modules go
# heaviest first, so that the last ones to finish are short (xdist hands whole modules out in the
# order of the collection).
BUILD_FREE = {"test_batch.py", "test_care.py", "test_core.py", "test_figure_objects.py", "test_figures_read.py",
              "test_folder_lock.py", "test_kernel.py", "test_layers.py", "test_linearization.py", "test_pid.py",
              "test_plots.py", "test_progress.py", "test_readme.py", "test_registry.py", "test_rng.py",
              "test_wheel.py"}
"""Modules none of whose tests read build/ (they build what they need under their tmp_path, or
nothing): test_wheel.py's wheel and its build in an empty folder, test_registry.py's FMUs of
throw-away controllers, the RNG's drivers."""
WEIGHT = {
    "test_wheel.py": 140, "test_binaries.py": 130, "test_compat.py": 107, "test_reproduce.py": 95, "test_docs.py": 72,
    "test_conformance.py": 71, "test_hostile_standalone.py": 46, "test_loop_fmu.py": 41, "test_fmus.py": 31,
    "test_chost.py": 28, "test_fmi3.py": 27, "test_standalone_hosts.py": 26, "test_sweep.py": 20, "test_modelica.py": 18,
    "test_batch.py": 18, "test_judges.py": 17, "test_site.py": 16, "test_registry.py": 14, "test_platforms.py": 13,
    "test_runtime.py": 13, "test_kernel.py": 13, "test_cosim.py": 11, "test_care.py": 11, "test_core.py": 10,
    "test_bad_input.py": 10, "test_hostile_studies.py": 10, "test_hostile_loop.py": 10, "test_rng.py": 9,
    "test_standalone.py": 8, "test_runtime_sanitized.py": 8, "test_runtime_env.py": 7, "test_tunable.py": 5,
    "test_stability.py": 5, "test_feasibility.py": 4, "test_hostile.py": 4, "test_one_validation.py": 4,
}
"""About how many seconds a module's tests take on 2 cores (the sum of ``--durations=0`` per
module, 2026-12-22, on a loaded machine scaled by 0.6 to an unloaded one; the suite's build
excluded); any other counts 1.  Only the order matters: a heavy module handed out last keeps
one worker busy while the other has nothing left."""


def pytest_configure(config):
    if hasattr(config, "workerinput"):  # an xdist worker: the controller has made the run's things
        return
    os.environ[helpers.RUN_ENV] = uuid.uuid4().hex  # the workers and the session build inherit it
    from mwip_fmi.fmu.runtime import COMPILE_CACHE_ENV

    if not os.environ.get(COMPILE_CACHE_ENV):  # the run's builds share the runtime's binaries
        _RUN["cache"] = tempfile.mkdtemp(prefix="mwip_compile_cache_")
        os.environ[COMPILE_CACHE_ENV] = _RUN["cache"]


def _module(nodeid: str) -> str:
    return nodeid.split("::", 1)[0].rsplit("/", 1)[-1]


def _start_build(config, nodeids) -> None:
    """Start the session build once, if a collected test may need build/."""
    if "build" in _RUN or config.option.collectonly:
        return
    if any(_module(n) not in BUILD_FREE for n in nodeids):
        _RUN["build"] = helpers.start_session_build()


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_node_collection_finished(node, ids):
    _start_build(node.config, ids)


def pytest_collection_finish(session):
    if not hasattr(session.config, "workerinput"):  # -n 0: this process collects and runs the tests
        _start_build(session.config, [i.nodeid for i in session.items])


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    if item.path.name not in BUILD_FREE:
        helpers.ensure_built()


def pytest_collection_modifyitems(config, items):
    for item in items:
        name = item.name.lower()
        if (item.path.name in SLOW_MODULES or SLOW_FIXTURES & set(getattr(item, "fixturenames", ()))
                or any(w in name for w in SLOW_WORDS)):
            item.add_marker(pytest.mark.slow)
    # stable: a module's tests keep their order
    items.sort(key=lambda i: (i.path.name not in BUILD_FREE, -WEIGHT.get(i.path.name, 1.0)))


def pytest_sessionfinish(session, exitstatus):
    _STATUS["code"] = int(exitstatus)
    build = _RUN.pop("build", None)
    if build is not None and build.poll() is None:  # no test waited for it (deselected, interrupted)
        build.terminate()
        build.wait()
    if "cache" in _RUN:
        shutil.rmtree(_RUN.pop("cache"), ignore_errors=True)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    """End the test process without shared-library destructors if an FMU with pythonfmu's
    own binary was loaded (a build without a C compiler): pythonfmu 0.7's destructor can
    corrupt the heap at exit (see mwip_fmi.cli.hard_exit).  With the native runtime the
    session ends normally, which also checks that unloading is safe."""
    from mwip_fmi.cosim import component

    if component.pythonfmu_binary_loaded:
        from mwip_fmi.cli import hard_exit

        hard_exit(_STATUS["code"])
