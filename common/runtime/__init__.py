"""The I/O side of one process of the Zenoh driver: the bus, the typed message bus, the core shell,
the sim clock and the run files."""
