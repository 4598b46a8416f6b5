"""``python -m jaxdmp.cli``: the training command."""

from jaxdmp.cli.command import entry

entry()
