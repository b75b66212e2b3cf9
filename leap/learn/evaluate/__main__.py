"""``python -m leap.learn.evaluate``: the same as ``leap-eval``."""

import sys

from leap.learn.evaluate.cli import main

if __name__ == "__main__":
    sys.exit(main())
