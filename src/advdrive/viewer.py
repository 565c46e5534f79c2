"""Placeholder replaced by the top-down viewer (pygame)."""
