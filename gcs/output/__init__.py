"""Output for people: tables and plots."""
