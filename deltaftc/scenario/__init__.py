"""What an episode is asked to do: scenario files, the reference trajectory and path planning (paper §7)."""
