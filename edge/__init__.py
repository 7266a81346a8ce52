"""The edge navigation service."""
