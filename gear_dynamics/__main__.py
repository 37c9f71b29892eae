"""``python -m gear_dynamics``: the same as the ``gear-dynamics`` command."""

import sys

from gear_dynamics.cli import main

sys.exit(main())
