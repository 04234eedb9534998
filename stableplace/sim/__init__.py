"""PyBullet simulation: the world wrapper, random drops, and the stability check."""
