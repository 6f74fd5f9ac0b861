"""Helpers shared by the G2P packages."""
