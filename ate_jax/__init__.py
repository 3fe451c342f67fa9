"""ate-jax: TE-PPO and ATE-PPO, jitted end to end."""
