"""Satellite-specific parts: rigid-body attitude-rate plant with flywheels, its
quasi-LPV Takagi-Sugeno model and the seed-001 reproduction (docs/method.md §5)."""
