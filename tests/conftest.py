import math

import pytest

from mwip_fmi.params import ACTUAL, NOMINAL, DisturbanceParams


@pytest.fixture
def quiet():
    """Table III switched off: deterministic, noise-free runs."""
    return DisturbanceParams.OFF


DEG = math.pi / 180
