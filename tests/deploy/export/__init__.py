"""Tests of lanebus.deploy.export."""
