"""celltwin: missions."""
