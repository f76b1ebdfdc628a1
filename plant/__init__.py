"""umarm plant: the MuJoCo pneumatic arm (generated from the host model's morphology), its 24 chambers,
the coupling to the node emulators, and the motion-capture emulation. See docs/plant.md."""
