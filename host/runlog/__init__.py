"""Run-folder writers: CAN trace, per-cycle state log, rerun recording, summary.json (I/O only).

Named runlog, not logging: a package named after the standard library's ``logging`` reads as it and
shadows it wherever ``host/`` itself is on the path. The configuration section stays ``[logging]``.
"""

from host.runlog.can_trace import CanTrace
from host.runlog.run_folder import RunFolder
from host.runlog.state_log import StateLog
from host.runlog.summary import write_summary

__all__ = ["CanTrace", "RunFolder", "StateLog", "write_summary"]
