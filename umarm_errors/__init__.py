"""User-facing errors shared by every part of umarm: the bottom layer of the import contract.

Why a package of its own: every layer raises these (the protocol for a bad DBC, the model for a bad
morphology file, the bench for a bad scenario, the CLI for a bad argument), so they must sit below all of
them and import nothing of the project (pyproject.toml ``[tool.importlinter]``, docs/CONVENTIONS.md). Inside
``dbc`` they would make the plant and the model depend on the protocol package only to raise a file error.

Anything a user can fix (a bad file, a bad argument, a bus that will not open) raises a subclass of
:class:`UmarmError`. The CLI turns it into one line on stderr and exit code 2, so a lab user sees what
to fix instead of a traceback.
"""


class UmarmError(Exception):
    """Base class of errors caused by input the user can correct; the CLI exits with code 2."""

    exit_code = 2

    def __str__(self) -> str:
        # One line whatever the message quotes: a TOML key, a path or an argument may hold a line break,
        # and the CLI's contract is one error line (line breaks shown escaped, as repr shows them).
        return one_line(super().__str__())


# What str.splitlines() breaks a line at.
_BREAKS = frozenset("\n\r\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029")


def one_line(text: str) -> str:
    """``text`` with every line break escaped (``\\n``), so it prints as one line."""
    if _BREAKS.isdisjoint(text):
        return text
    return "".join(repr(ch)[1:-1] if ch in _BREAKS else ch for ch in text)


class ConfigError(UmarmError):
    """A configuration or data file (morphology, task, scenario, DBC) is malformed or contradictory."""


class BusError(UmarmError):
    """A bus that cannot be opened or written (bad spec, missing interface, device down).

    Here, not in ``host.can_io``, because the host and the node emulation's standalone driver
    (``node_emulator.driver``) both open buses and must not import each other.
    """
