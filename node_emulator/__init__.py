"""umarm: node_emulator."""
