"""The scenarios shipped with deltaftc (TOML); the format is in README.md beside this file."""
