"""Lemma 1 as analysis: the reduced loop (17)+(18), its linearisation and Floquet rates, and the
check of V in the sampled closed loop. Floor 3 (uses robot/, loops/)."""
