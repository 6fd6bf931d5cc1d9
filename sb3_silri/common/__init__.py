"""Pieces shared by the algorithms of this package."""
