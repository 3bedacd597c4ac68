"""trustpatrol common package."""
