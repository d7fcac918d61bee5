"""The episode loop around the MuJoCo plant, in two engines (Python and compiled), and batches of episodes."""
