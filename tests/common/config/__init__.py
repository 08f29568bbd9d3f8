"""Tests of lanebus.common.config."""
