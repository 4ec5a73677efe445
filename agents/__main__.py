"""``python -m agents``: the ``quad-formation`` console script (same as ``python -m agents.cli``)."""

import sys

from agents.cli import main

sys.exit(main())
