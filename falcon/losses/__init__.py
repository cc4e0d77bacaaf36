"""Losses: PPO with the shared trunk run once, and the auxiliary losses."""
