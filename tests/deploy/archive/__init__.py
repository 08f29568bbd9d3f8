"""Tests of lanebus.deploy.archive."""
