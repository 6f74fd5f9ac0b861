"""Cyclic joint-space tasks (trot, closed orbits) for the quadruped's legs."""
