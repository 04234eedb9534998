"""Training of the three stages: one loop shared by every stage and variant."""
