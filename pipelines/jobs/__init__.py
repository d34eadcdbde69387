"""The jobs the CLI starts: generate, train, evaluate, plan, trial and run."""
