"""Tests of lanebus.deploy."""
