"""The closed loops: in process (plant + controller), through the FMI master (fmpy) and as an
SSP. They record Traces; they judge nothing. Floor 2 (uses robot/)."""
