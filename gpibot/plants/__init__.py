"""Models that the simulations drive. A model describes; running it is a separate function."""
