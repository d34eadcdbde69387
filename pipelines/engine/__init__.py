"""The run engine: run directory, lock, driver, executors, workers and status."""
