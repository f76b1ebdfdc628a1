"""Subprocess entry point of ``PrivateNetwork.python_call``: ``netns_call.py module:function JSON_ARGS``.

Runs the function and prints ``RESULT <json>`` as the last line (anything else printed, e.g. a READY
handshake line, passes through). Kept tiny so a failure's traceback on stderr is the function's own.
"""

from __future__ import annotations

import importlib
import json
import sys


def main(argv: list[str]) -> int:
    if len(argv) != 2 or ":" not in argv[0]:
        print("usage: netns_call.py module:function JSON_ARGS", file=sys.stderr)
        return 2
    module_name, func_name = argv[0].split(":", 1)
    func = getattr(importlib.import_module(module_name), func_name)
    result = func(*json.loads(argv[1]))
    print("RESULT " + json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
