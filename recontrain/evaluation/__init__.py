"""The paper's evaluations: meshes by MISE, Occupancy Networks metrics, the report."""
