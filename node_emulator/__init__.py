"""umarm: the 24 valve-embedded node firmware emulations (see docs/node_emulator.md).

Entry points: ``node_emulator.bank.NodeBank`` (the 24 nodes as the plant and one bus handle see them),
``node_emulator.config.load_config`` (parameters), ``node_emulator.chamber.FixedVolumeChamber`` and
``node_emulator.driver.BusDriver`` (standalone runs). Imports stay lazy here so ``import node_emulator``
does not load cantools.
"""
