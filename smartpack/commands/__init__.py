"""Subcommands of the ``smartpack`` command, one module each."""
