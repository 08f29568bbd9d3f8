"""Tests of lanebus.learner."""
