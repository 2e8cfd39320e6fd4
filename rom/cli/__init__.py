"""The ``shaftrom`` command line: one module per command group; parsing and printing only."""

from rom.cli.main import cli, main

__all__ = ["cli", "main"]
