"""Tests of lanebus.deploy.cli."""
