"""Run-folder writers: CAN trace, per-cycle state log, rerun recording, summary.json (I/O only)."""

from host.logging.can_trace import CanTrace
from host.logging.run_folder import RunFolder
from host.logging.state_log import StateLog
from host.logging.summary import write_summary

__all__ = ["CanTrace", "RunFolder", "StateLog", "write_summary"]
