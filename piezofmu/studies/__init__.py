"""What the commands run beyond a single simulation: the demo, the directly excited
bimorph and parameter sweeps."""
