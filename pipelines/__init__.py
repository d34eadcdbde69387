"""Orchestration for recon-grasp: config (the typed pipeline schema and its loader), engine (run directory,
lock, driver, executors, workers, status), stages (what `generate` makes) and jobs (what the CLI starts);
beside them the console and the one-line errors."""

import recongen  # noqa: F401  (pins OpenBLAS's kernels before numpy loads)
