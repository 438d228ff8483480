"""The orchestration: campaign jobs, the executors (local pool, Dask), and jetcub verify.
Floor 6 (uses every floor below); the CLI (verification/cli.py) sits on top."""
