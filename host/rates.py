"""The control rates the host accepts, in a module of its own so the CLI's ``--help`` can name the bound
without importing the scheduler (asyncio, numpy): ``umarm host --help`` stays fast."""

MAX_RATE_HZ = 1000.0  # the fastest control rate the scheduler runs (Hz)


def check_rate_hz(rate_hz: float, label: str = "--rate-hz {}") -> None:
    """A control rate the scheduler runs, else UmarmError naming it (``label`` with the value, e.g.
    ``"--rate-hz {}"`` on a command line, ``"control rate {} Hz"`` in an API). One check for every
    entry point that takes a rate, so each says the same thing."""
    import math

    from umarm_errors import UmarmError

    if not (math.isfinite(rate_hz) and 0.0 < rate_hz <= MAX_RATE_HZ):
        raise UmarmError(f"{label.format(f'{rate_hz:g}')}: expected a rate in (0, {MAX_RATE_HZ:g}] Hz")


def check_duration_s(duration_s: float | None, label: str = "--duration {}") -> None:
    """None (the task's own length) or a positive number of seconds, else UmarmError naming it."""
    import math

    from umarm_errors import UmarmError

    if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0):
        raise UmarmError(f"{label.format(f'{duration_s:g}')}: expected a positive number of seconds")
