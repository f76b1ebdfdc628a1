"""The control rates the host accepts, in a module of its own so the CLI's ``--help`` can name the bound
without importing the scheduler (asyncio, numpy): ``umarm host --help`` stays fast."""

MAX_RATE_HZ = 1000.0  # the fastest control rate the scheduler runs (Hz)
