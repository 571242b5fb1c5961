import os
import sys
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

# The suite's FMUs (build/) record this machine's Python, as `mwip-fmi build --record-python` does:
# the C-host tests check that the runtime finds it by itself.  tests/test_binaries.py builds the
# default, distributable FMUs (no record) apart and checks that no file of them names this machine.
os.environ.setdefault("MWIP_FMI_RECORD_PYTHON", "1")

_STATUS = {"code": 0}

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


def pytest_collection_modifyitems(config, items):
    for item in items:
        name = item.name.lower()
        if (item.path.name in SLOW_MODULES or SLOW_FIXTURES & set(getattr(item, "fixturenames", ()))
                or any(w in name for w in SLOW_WORDS)):
            item.add_marker(pytest.mark.slow)


def pytest_sessionfinish(session, exitstatus):
    _STATUS["code"] = int(exitstatus)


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
