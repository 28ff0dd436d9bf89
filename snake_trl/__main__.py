"""``python -m snake_trl``: the ``snake-trl`` command."""

import sys

from snake_trl.cli import main

sys.exit(main())
