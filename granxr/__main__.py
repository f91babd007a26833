"""``python -m granxr``: the ``granxr`` command (:func:`granxr.cli.main`)."""

import sys

from granxr.cli import main

if __name__ == "__main__":
    sys.exit(main())
