"""``python -m agents.cli``: the ``quad-formation`` console script."""

import sys

from . import main

sys.exit(main())
