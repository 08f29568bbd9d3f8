"""Tests of lanebus.actors.evaluation."""
