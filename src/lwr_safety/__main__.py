"""``python -m lwr_safety``: the same as the ``lwr-safety`` command."""

import sys

from lwr_safety.cli import main

if __name__ == "__main__":
    sys.exit(main())
