"""The ``umarm`` console command: one entry point, one module per subcommand.

Each subcommand lives in its own module under ``tools/`` exposing ``add_arguments(parser)`` and
``run(args) -> int``. The registry below holds only names and one-line help texts, so ``umarm --help``
stays fast and a subcommand's heavy imports (MuJoCo, rerun) load only when it runs.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import NoReturn

from umarm_errors import UmarmError, one_line

# name -> (module, one-line help). Add a line here when a subcommand lands.
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("tools.cmd_demo", "the main job: the paper's figure-8, real host vs emulated arm"),
    "compliance": ("tools.cmd_compliance", "tip compliance, stiffness and compliance Jacobian at a state"),
    "bus-report": ("tools.cmd_bus_report", "worst-case CAN bus load and response times (Davis 2007)"),
    "dbc-c": ("tools.cmd_dbc_c", "generate C pack/unpack code for the valve firmware"),
    "validate-compliance": ("tools.cmd_validate_compliance",
                            "the paper's simulated compliance validation on the MuJoCo plant (tip forces)"),
    "host": ("tools.cmd_host", "the real-time host controller (IK + IC + dual-loop PID) on a CAN bus"),
    "perf": ("tools.cmd_perf", "controller step and model evaluation timing (p50/p99 in microseconds)"),
    "monitor": ("tools.cmd_monitor", "live table of the 24 valve nodes (state, pressure, errors)"),
    "step-response": ("tools.cmd_step_response", "node regulator step response (rise, overshoot, error)"),
    "bench": ("tools.cmd_bench", "the emulated arm on a CAN bus (plant, nodes, mocap, faults)"),
    "reconfig": ("tools.cmd_reconfig",
                 "reconfiguration study (paper Fig. 8): baseline vs S-curve isotropy at q = 0"),
    "ic-benchmark": ("tools.cmd_ic_benchmark",
                     "static IC benchmark (paper Table I): iterative IK+IC vs differential evolution"),
    "ic-tradeoff": ("tools.cmd_ic_tradeoff",
                    "Table I as curves: error and time vs posture spread, error-time fronts of both solvers"),
    "figure8": ("tools.cmd_figure8", "figure-8 with compliance switching (paper Fig. 5): iterative vs DE"),
    "replay": ("tools.cmd_replay", "replay a CAN trace's pressure targets into the plant (paper Fig. 7)"),
    "compare": ("tools.cmd_compare", "compare two run folders' metrics side by side, with differences"),
    "hil": ("tools.cmd_hil", "one HIL scenario (faults, task, expectations) in virtual or real time"),
    "commission": ("tools.cmd_commission",
                   "check nodes, tubes and sensors one muscle at a time before the first closed loop"),
    "pose-bridge": ("tools.cmd_pose_bridge",
                    "motion-capture link poses -> joint angles -> the host's pose datagrams"),
    "campaign": ("tools.cmd_campaign",
                 "a matrix of HIL scenario points x seeds in parallel (local workers or a Dask cluster)"),
}


class _SubcommandParser(argparse.ArgumentParser):
    """A subcommand's parser: a bad option is one line and exit 2, like every other user error (the
    usage is one ``--help`` away), not argparse's usage block followed by the message."""

    def error(self, message: str) -> NoReturn:
        # one_line: the message quotes the user's words ("unrecognized arguments: ..."), line breaks too
        self.exit(2, f"{self.prog}: error: {one_line(message)} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="umarm",
        description="umarm: firmware-emulation and HIL test bench for the 12-axis rigid-soft pneumatic arm.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_module, help_text) in COMMANDS.items():
        sub.add_parser(name, help=help_text, add_help=False)
    return parser


_RUN_FOLDER = "host.runlog.run_folder"


def _run_folders_created() -> int:
    module = sys.modules.get(_RUN_FOLDER)
    return module.created_mark() if module is not None else 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    if not argv or argv[0] in ("-h", "--help"):
        parser.print_help()
        return 0 if argv else 2
    name = argv[0]
    if name not in COMMANDS:  # one line, as every other error (it names the commands; umarm -h has the rest)
        print(f"umarm: error: unknown command {name!r}; choose from {', '.join(COMMANDS)}", file=sys.stderr)
        return 2
    module_name, help_text = COMMANDS[name]
    module = importlib.import_module(module_name)
    sub = _SubcommandParser(prog=f"umarm {name}", description=help_text)
    module.add_arguments(sub)
    try:
        args = sub.parse_args(argv[1:])
    except SystemExit as exc:  # --help (0) or a bad option (2, one line): the code, as from a run
        return exc.code if isinstance(exc.code, int) else 2
    # Run folders are made by host.runlog.run_folder, imported only by the commands that record
    # something (importing it here would load python-can and numpy for every ``umarm --help``).
    mark = _run_folders_created()
    code = 1  # a traceback leaves exit code 1
    try:
        code = int(module.run(args) or 0)
        return code
    except UmarmError as exc:
        print(f"umarm {name}: error: {exc}", file=sys.stderr)
        code = exc.exit_code
        return code
    except KeyboardInterrupt:
        print(f"umarm {name}: interrupted", file=sys.stderr)
        code = 130
        return code
    finally:
        if code != 0 and (folders := sys.modules.get(_RUN_FOLDER)) is not None:
            folders.remove_empty_since(mark)  # a failed start leaves no empty run folder behind


if __name__ == "__main__":
    sys.exit(main())
