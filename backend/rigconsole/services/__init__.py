"""Long-running work of the web process, with threads and storage: scans, plans, calibration.
The pure packages (kinematics, collision, control, planning algorithms, mapping maths) import
nothing from here."""
