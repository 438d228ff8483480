"""Searches for worst cases: hypothesis strategies, the reduced-loop exploration and the
closed-loop falsification. Floor 5 (uses the floors below)."""
