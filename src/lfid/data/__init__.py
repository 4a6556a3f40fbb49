"""From the simulator to training data: the status cache, sample datasets, torch datasets."""
