"""The paper's experiments as reusable maths (no I/O): static IC benchmark (Table I), reconfiguration
study (Fig. 8). The ``umarm`` commands in ``tools/cmd_ic_benchmark.py`` and ``tools/cmd_reconfig.py``
parse, print and plot; everything they report is computed here from ``host.model`` and the host
controller's own IK/IC steps (``host.controller.ik`` / ``ic``), so the benchmark measures what runs on
the arm.
"""
