"""``python -m verification.requirements.stl SPEC.toml [TRACE.npz ...]`` (see .command)."""

from .command import main

raise SystemExit(main())
