"""Tests of lanebus.common.envs."""
