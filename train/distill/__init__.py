"""Teacher → student distillation (InterMimic): teachers act early, the student takes over, PPO + imitation loss."""
