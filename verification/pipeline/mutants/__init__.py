"""The suite measures its own power: seeded faults (mutants) and the kill matrix (``jetcub mutants``).

- :mod:`.catalog`: the catalog of seeded faults (``catalog.toml``: name, file, the exact original
  text, its replacement, the real mistake it models), validated and applied to a copy;
- :mod:`.runner`: copies the packages into a temporary folder, applies one mutant, runs a suite
  there in a subprocess (that copy first on ``sys.path``, its own robot cache), reads its
  verdicts and classifies the mutant against the unmodified code's run: killed when a
  requirement that passes on the unmodified code fails or errors;
- :mod:`.subset`: a small suite (a few requirements on short runs) for the machinery's own tests;
- :mod:`.probe`: the short run or call that shows a mutant changes behaviour (no equivalent mutants).
"""
