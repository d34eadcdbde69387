import recongen  # noqa: F401  (pins OpenBLAS's kernels before any test module loads numpy, as the CLI does)
