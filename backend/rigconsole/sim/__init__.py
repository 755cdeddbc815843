"""The simulated rig: the world, the arm, and byte-level emulators of the serial devices."""
