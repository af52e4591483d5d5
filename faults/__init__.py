"""celltwin: faults."""
