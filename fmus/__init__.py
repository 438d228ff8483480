"""FMI 2.0 co-simulation packaging of jetcub (pythonfmu slaves).

- :mod:`fmus.controller_fmu` — ``JetcubController``: the flight controller (controller/) as an FMU;
- :mod:`fmus.plant_fmu` — ``JetcubPlant``: the DART plant (plant/) as an FMU;
- :mod:`fmus.fmi_layer` — the FMI layer both share (declarations, guarded calls, time checks, state);
- :mod:`fmus.build` — ``build_all(urdf, out_dir)`` writes both .fmu files (default fmus/build/, git-ignored);
- ``fmi2_status_shim.c`` — the FMUs' binary in front of pythonfmu's, so rejected calls return fmi2Error.

fmus imports controller, plant and pythonfmu only (docs: ../shared/design/ARCHITECTURE.md).
"""
