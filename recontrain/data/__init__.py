"""Datasets over the done shards of a run, and the encoder's geometry cached per cloud."""
