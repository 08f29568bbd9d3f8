"""Tests of lanebus.learner.policy_gradient."""
