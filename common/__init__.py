"""What every participant shares, in three layers: ``model`` (pure), ``wire`` (pure), ``runtime`` (I/O)."""
