"""MuJoCo simulation of the tendon-driven quadruped behind the robot's topics and services."""
