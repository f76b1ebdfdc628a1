"""umarm: host/model."""
