"""``python -m diffwalk``: the same as the ``diffwalk`` command."""

import sys

from .cli import main

sys.exit(main())
