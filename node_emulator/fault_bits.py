"""The fault bits of ``dbc.names.FaultFlag`` as plain ints, for the firmware and the hardware monitors.

Why plain ints: IntFlag arithmetic costs microseconds on the per-frame and per-tick paths.
"""

from dbc.names import FaultFlag

OVERPRESSURE = int(FaultFlag.OVERPRESSURE)
SENSOR_FAULT = int(FaultFlag.SENSOR_FAULT)
WATCHDOG_HOLD = int(FaultFlag.WATCHDOG_HOLD)
WATCHDOG_SAFE = int(FaultFlag.WATCHDOG_SAFE)
VALVE_FAULT = int(FaultFlag.VALVE_FAULT)
SUPPLY_LOW = int(FaultFlag.SUPPLY_LOW)
E2E_ERRORS = int(FaultFlag.E2E_ERRORS)
TARGET_CLAMPED = int(FaultFlag.TARGET_CLAMPED)
# Faults that latch and put the node in FAULT until an NMT RESET.
LATCHED = OVERPRESSURE | SENSOR_FAULT | VALVE_FAULT
