"""celltwin: the vocabulary every package shares.

The stream catalogue, the event record, the strict configuration base and the user-error type.
It imports nothing of the project and no pybullet, so every package may import it, the
predictor included, without an arrow running back up.
"""
