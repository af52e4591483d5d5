"""celltwin: robots."""
