"""Simulated vehicles: the follower rule, sensing, the batch simulator and the vehicle process."""
