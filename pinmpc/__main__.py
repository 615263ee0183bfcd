"""``python -m pinmpc`` is the ``pinmpc`` command."""

import sys

from .cli import main

sys.exit(main())
