"""Speed benchmarks: they print figures and assert nothing (speed depends on the machine).

Why one folder: "bench" is the emulated arm on a bus (``bench/``), and the benchmarks were spread over
``tools/bench_*.py``, ``node_emulator/benchmark.py`` and ``tests/protocol/bench_protocol.py``. Each module
runs as ``python -m benchmarks.NAME``: ``model_speed``, ``plant_speed``, ``system_speed``, ``wakeup``,
``node_bank_speed``, ``protocol_speed``. The top layer of the import contract: a benchmark may import
anything, nothing imports a benchmark.
"""
