"""Shipped mission files (TOML)."""
