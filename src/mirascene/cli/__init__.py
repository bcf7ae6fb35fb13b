"""The ``mira-scene`` command line: :func:`main` and one module per command."""

from mirascene.cli.app import main

__all__ = ["main"]
