"""Tests of bench/: the results report."""
