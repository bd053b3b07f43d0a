"""``python -m hexcert``: the ``hexcert`` command line."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
