"""The records wing: run records and their files, storage faults, stores, ownership."""
