"""The host's name for umarm's user-facing errors, defined in :mod:`umarm_errors`.

Why this module is still here: the errors moved to ``umarm_errors`` (the bottom layer, so the protocol,
the node emulation and the plant can raise them without importing the host), and code written against
``host.errors`` on other branches keeps working. New code imports ``umarm_errors``.
"""

from umarm_errors import BusError, ConfigError, UmarmError, one_line

__all__ = ["BusError", "ConfigError", "UmarmError", "one_line"]
