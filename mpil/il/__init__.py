"""Imitation learning: losses, the trainer and closed-loop replanning inference (Sec. 3.4-3.5)."""
