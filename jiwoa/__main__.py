"""``python -m jiwoa``: the command line (:mod:`jiwoa.cli`)."""

import sys

from jiwoa.cli import main

if __name__ == "__main__":
    sys.exit(main())
