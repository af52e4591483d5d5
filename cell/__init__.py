"""celltwin: cell."""
