"""Many flights at once: sweep files, the Ray engine, the results table and report, and
the Optuna search (`quadarm-sitl sweep`, `quadarm-sitl tune`; docs/sweeps.md)."""
