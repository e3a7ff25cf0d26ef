"""The ``pvfc-hil`` command line: :func:`main` and one module per subcommand."""

from hil.cli.main import main

__all__ = ["main"]
