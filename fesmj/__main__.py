"""``python -m fesmj``: the same as the ``fesmj`` command."""

import sys

from fesmj.cli import main

sys.exit(main())
