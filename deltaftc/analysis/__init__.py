"""What an episode record says: the criteria (paper eq 62) and the fault story."""
