"""Evaluation campaigns: paired trials of controllers, their statistics and the campaign report."""
