"""``python -m rcmarm.cli``: the ``rcmarm`` command."""

import sys

from . import main

sys.exit(main())
