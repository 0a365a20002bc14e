"""Tuning from logged traffic: rebuild a run from its log, replay the observer, report."""
