"""Batched motion-imitation environment on the MuJoCo G1: physics backends, domain randomisation, reference
motions, observations, rewards, terminations and resets."""
