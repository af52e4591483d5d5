"""celltwin: predictor."""
