"""Errors that mean bad input: the CLI prints their one-line message and exits 2, having written nothing."""


class BadInput(Exception):
    """Usage, config, source, lock or resume problem, reported as one line."""


class LockHeld(BadInput):
    """Another driver holds the run (or the same slice of it)."""


class ConfigChanged(BadInput):
    """The run was created with a different config."""
