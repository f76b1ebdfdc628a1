"""umarm: plant."""
