"""``python -m jaxdmp.cli``: the training command."""

import sys

from jaxdmp.cli.command import main

sys.exit(main())
