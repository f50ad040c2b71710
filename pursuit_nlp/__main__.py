"""``python -m pursuit_nlp``: the same as the ``pursuit-nlp`` command."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
