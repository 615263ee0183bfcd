"""``python -m pinmpc`` is the ``pinmpc`` command."""

import sys

from .cli import console_main

sys.exit(console_main())
