"""umarm: dbc."""
