"""g1stack.train.motion: the motion library — reference clips, importers, resampling, generated motions."""
