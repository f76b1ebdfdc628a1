"""Typed, located access to parsed TOML tables: :mod:`umarm_config`, under the name the host's readers
(and the engineers adding sections to ``host/config.py``) have always imported it by.

The reader lives in ``umarm_config`` because the model, the node emulators and the bench read TOML files
too and may not import ``host`` (the import contract, docs/CONVENTIONS.md).
"""

from umarm_config import Fields, is_finite_number, read_toml

__all__ = ["Fields", "is_finite_number", "read_toml"]
