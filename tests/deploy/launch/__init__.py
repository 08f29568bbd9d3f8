"""Tests of lanebus.deploy.launch."""
