"""Tests of lanebus.common."""
