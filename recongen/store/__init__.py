"""What the stages write: completion records, HDF5 shards and their schema, MCAP logs."""
