"""User-facing errors shared by every part of umarm.

Anything a user can fix (a bad file, a bad argument, a bus that will not open) raises a subclass of
:class:`UmarmError`. The CLI turns it into one line on stderr and exit code 2, so a lab user sees what
to fix instead of a traceback.
"""


class UmarmError(Exception):
    """Base class of errors caused by input the user can correct; the CLI exits with code 2."""

    exit_code = 2


class ConfigError(UmarmError):
    """A configuration or data file (morphology, task, scenario, DBC) is malformed or contradictory."""
