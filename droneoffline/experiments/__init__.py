"""Experiments: the Lineworld study, flight renders and plots of runs."""
