"""Tests of lanebus.learner.dqn."""
