"""Training script; the same as the installed ``jaxdmp-train`` command."""

import sys

from jaxdmp.cli import main

if __name__ == "__main__":
    sys.exit(main())
