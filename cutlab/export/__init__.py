"""Exports of stored data to the formats other tools read (``cutlab export``).

Modules: ``lerobot`` (a dataset version as a LeRobot v3.0 dataset).
"""
