"""umarm HIL regression suite: the real host and bench processes over a cross-process transport."""
