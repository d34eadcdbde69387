"""The pipeline config: its typed schema, and the loader of files and --set overrides."""
