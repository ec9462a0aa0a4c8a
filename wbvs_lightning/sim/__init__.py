"""Simulation: assets, SAPIEN rendering (and, with the servo issue, the Panda robot)."""
