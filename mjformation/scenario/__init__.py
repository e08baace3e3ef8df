"""Scenario files, the parts of :mod:`mjformation.config`: settings types, the TOML reader,
``extends`` resolution, and the checks and cost bounds across fields."""
