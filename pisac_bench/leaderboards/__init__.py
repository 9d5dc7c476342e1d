"""Leaderboards: schema, validation, building from run records, aggregates, rendering."""
