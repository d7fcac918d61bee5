"""Looking at episodes: figures, reports, rerun recordings and offscreen videos."""
