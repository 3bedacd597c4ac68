"""trustpatrol agents package."""
