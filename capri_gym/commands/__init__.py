"""Subcommands of the ``capri`` command line."""
