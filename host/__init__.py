"""umarm: host."""
