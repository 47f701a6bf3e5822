"""The JSON-lines protocol the third-party test clients speak to the Rust
tests: one line per step on stdout, and nothing else there (libraries that
print or log are sent to stderr)."""

import json
import sys

_OUT = sys.stdout
sys.stdout = sys.stderr


def emit(step, ok, result=None, error=None):
    line = {"step": step, "ok": ok, "result": result, "error": error}
    _OUT.write(json.dumps(line, default=str) + "\n")
    _OUT.flush()
