"""Plant speed figures: real-time factors of the plant alone and of the plant with the 24 node emulators.

Run: ``python -m benchmarks.plant_speed [--seconds 5] [--arm baseline] [--dt 0.002,0.001] [--no-realtime]``.
Prints, for MuJoCo timesteps of 2 ms and 1 ms (implicitfast):
  * plant alone, lock-step, 24 chambers integrating (valves shut, sealed gas compressing) - goal >= 20x;
  * plant alone, lock-step, ideal pressure sources;
  * plant alone + mocap emulation at 120 Hz (datagrams to a loopback reader);
  * plant + the 24 nodes' 1 kHz hardware layer only (sensors, regulators, valves; targets set directly);
  * plant + 24 node emulators (NodeBank firmware, sensors, regulators, valves) + the cyclic DBC frames
    that keep them regulating (150 Hz SYNC + targets in, 24 status frames out), lock-step - goal >= 15x
    (issue 16), also per CPU second of this process (a shared machine blurs the wall-clock figure);
  * the same paced in real time for a short run: real-time factor and worst lag.
Speed figures live here and not in tests: they depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import contextlib
import time

import numpy as np

from bench.node_coupling import NodeDrivenPlant, RegulatedPlant
from host.model import load_arm
from host.pose_source import PoseSource
from node_emulator.regulator import REGULATE
from plant.arm_plant import ArmPlant
from plant.mocap_emulation import MocapConfig
from plant.mocap_stream import MocapStream
from plant.mocap_udp import MocapSender
from plant.pacing import run_lockstep, run_realtime

_CPU: list[float] = []  # simulated seconds per CPU second of the last _lockstep (what load does not blur)


def _lockstep(step, dt: float, seconds: float) -> float:
    step()  # warm-up (first-call allocations)
    cpu0 = time.process_time()
    rtf = run_lockstep(step, dt, round(seconds / dt)).real_time_factor
    _CPU[:] = [round(seconds / dt) * dt / max(time.process_time() - cpu0, 1e-9)]
    return rtf


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per figure (default 5)")
    ap.add_argument("--arm", default="baseline")
    ap.add_argument("--dt", default="0.002,0.001", help="plant timesteps, s (default 0.002,0.001)")
    ap.add_argument("--no-realtime", action="store_true", help="skip the real-time paced run")
    args = ap.parse_args()
    arm = load_arm(args.arm)
    _, p0 = arm.default_state()
    rng = np.random.default_rng(0)
    target = np.clip(p0 + rng.uniform(-50e3, 50e3, 24), arm.p_min, arm.p_max)
    print(f"arm {arm.morph.name}, {args.seconds:g} s simulated per figure, integrator implicitfast")
    for dt in (float(v) for v in args.dt.split(",")):
        plant = ArmPlant(arm, timestep_s=dt)
        plant.reset(None, target)
        plant.use_valves()
        plant.set_tip_force(np.array([0.5, 0.0, 0.0]))
        rtf_sealed = _lockstep(plant.step, dt, args.seconds)

        plant = ArmPlant(arm, timestep_s=dt)
        plant.set_ideal_pressures(target)
        rtf_ideal = _lockstep(plant.step, dt, args.seconds)

        # the host's pose source, as on the real arm
        reader = PoseSource("udp://127.0.0.1:0", clock=time.monotonic)
        with contextlib.closing(reader), MocapSender(port=reader.port) as sender:
            plant = ArmPlant(arm, timestep_s=dt)
            plant.set_ideal_pressures(target)
            stream = MocapStream(plant, sender, MocapConfig())

            def step_mocap(plant=plant, stream=stream, reader=reader) -> None:
                plant.step()
                stream.after_step()
                reader.poll()

            rtf_mocap = _lockstep(step_mocap, dt, args.seconds)

        plant = ArmPlant(arm, timestep_s=dt)
        plant.reset(None, target)
        hw_only = NodeDrivenPlant(plant)
        reg = hw_only.bank.hardware.regulator
        for i in range(24):
            reg.set_mode(i, REGULATE)
        reg.target_kpa[:] = target * 1e-3
        rtf_hw = _lockstep(hw_only.step, dt, args.seconds)

        plant = ArmPlant(arm, timestep_s=dt)
        plant.reset(None, target)
        rp = RegulatedPlant(plant)
        rp.hold(target)
        rtf_nodes = _lockstep(rp.step, dt, args.seconds)
        cpu_nodes = _CPU[0]
        rt = None if args.no_realtime else run_realtime(rp.step, dt, min(args.seconds, 3.0))
        print(f"dt {dt * 1e3:.0f} ms: plant + 24 chambers {rtf_sealed:6.1f}x (goal >= 20) | ideal sources "
              f"{rtf_ideal:6.1f}x | + mocap 120 Hz {rtf_mocap:6.1f}x")
        print(f"          + 24 nodes' hardware layer {rtf_hw:5.1f}x | + 24 node emulators with firmware and "
              f"150 Hz DBC traffic {rtf_nodes:5.1f}x (goal >= 15; per CPU second {cpu_nodes:5.1f}x)")
        if rt is not None:
            print(f"          real-time paced with nodes: {rt.summary()}")


if __name__ == "__main__":
    t0 = time.perf_counter()
    main()
    print(f"benchmark took {time.perf_counter() - t0:.1f} s wall")
