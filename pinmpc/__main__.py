"""``python -m pinmpc`` is the ``pinmpc`` command."""

import sys

from pinmpc.console import main

sys.exit(main())
