"""FMI 2.0 co-simulation: dhkit's plant, controller and vessel as FMUs (pythonfmu), run in FMPy and libcosim."""
