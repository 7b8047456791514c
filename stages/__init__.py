"""cloudgrid's stages. Each module is one stage family; every algorithm is a plain function on NumPy
arrays (``from stages.grid import cast_counters``), registered as a pipeline stage by a thin wrapper."""
