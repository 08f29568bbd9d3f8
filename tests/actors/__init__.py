"""Tests of lanebus.actors."""
