"""Subcommands of `ontime`, one module each."""
