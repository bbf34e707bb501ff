"""Tests of rehearse/record."""
