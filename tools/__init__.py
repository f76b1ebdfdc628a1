"""umarm: tools."""
