"""What a requirement is and how it is measured: the registry and verdict type, the per-run
figures, the task and campaign checks, the oracles, the FMU checks and interface contract, the STL
specs. Floor 4 (uses the floors below)."""
