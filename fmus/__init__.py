"""FMI 2.0 co-simulation packaging of jetcub (pythonfmu slaves).

- :mod:`fmus.controller_fmu` — ``JetcubController``: the flight controller (controller/) as an FMU;
- :mod:`fmus.plant_fmu` — ``JetcubPlant``: the DART plant (plant/) as an FMU;
- :mod:`fmus.controller_interface` — the controller FMU's diagnostic outputs and parameter values (for masters);
- the FMI layer both share: :mod:`fmus.fmi_layer` — ``Fmi2Slave`` (the state machine, time checks, FMU
  state) on :mod:`fmus.fmi_variables` (declared variables, guarded fmi2Get*/fmi2Set*, packed buffers)
  and :mod:`fmus.fmi_declarations` (``Group``, units, the model description);
- :mod:`fmus.build` — ``build_all(urdf, out_dir)`` writes both .fmu files (default fmus/build/, git-ignored);
- ``fmi2_status_shim.c`` — the FMUs' binary in front of pythonfmu's, so rejected calls return fmi2Error.

fmus imports controller, plant and pythonfmu only (docs/architecture.md). Nothing is imported
here: this file is bundled in both FMUs, whose code imports its bundled copies only.
"""
