"""``python -m gear_harness.cli``: the command line, as ``gear-harness`` or ``python -m gear_harness``."""

import sys

from . import main

sys.exit(main())
