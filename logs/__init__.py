"""celltwin: logs."""
