"""Monte Carlo fault campaigns."""
