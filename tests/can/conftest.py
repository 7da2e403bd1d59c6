"""The CAN tests share the top-level fixtures (tests/conftest.py: the leak guard)."""
