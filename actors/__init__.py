"""Actors: drive an env with the newest policy and publish what happens as Rollout messages."""
