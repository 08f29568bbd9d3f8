"""Whole-system tests: `lanebus train` runs that must learn (CartPole, lane switching), the smoke run, the fuzzed bus."""
