"""The errors the command line turns into exit codes, in a module of their own so that the CLI,
the campaign engine, the harness and MIL can share them without importing each other."""

from __future__ import annotations


class UsageError(Exception):
    """A user's mistake on the command line: exit 2 with one line."""
