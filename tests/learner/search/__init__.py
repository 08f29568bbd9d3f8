"""Tests of lanebus.learner.search."""
