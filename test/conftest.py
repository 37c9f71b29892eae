import os
import sys

import pytest

# Tests import the package from the source tree (an editable install puts it there too).
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.fixture(scope='session')
def light():
    from gear_dynamics.params import preset
    return preset('paper-light')


@pytest.fixture(scope='session')
def heavy():
    from gear_dynamics.params import preset
    return preset('paper-heavy')
