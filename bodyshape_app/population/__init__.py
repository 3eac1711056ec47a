"""The population behind a model: survey statistics, key dimensions, accommodation, families, exploration."""
