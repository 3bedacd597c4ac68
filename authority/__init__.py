"""trustpatrol authority package."""
