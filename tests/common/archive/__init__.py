"""Tests of lanebus.common.archive."""
