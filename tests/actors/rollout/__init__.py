"""Tests of lanebus.actors.rollout."""
