"""Neural networks of the three stages: PointNet++ building blocks, generator, refiner, discriminator, losses."""
