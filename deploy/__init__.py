"""trustpatrol deploy package."""
