"""Stages put together: one method on one task (`run`), a grid of them over Ray (`sweep`), their table (`report`)."""
