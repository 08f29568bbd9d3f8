"""Tests of lanebus.deploy.observe."""
