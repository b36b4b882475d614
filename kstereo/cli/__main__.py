"""``python -m kstereo.cli`` (and ``torchrun ... -m kstereo.cli bench``): the command line, as ``-m kstereo``."""

import sys

from kstereo.cli import main

if __name__ == "__main__":
    sys.exit(main())
