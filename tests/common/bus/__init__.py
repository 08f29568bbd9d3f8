"""Tests of lanebus.common.bus."""
