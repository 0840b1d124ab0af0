"""``python -m shelljax.designs [DIR]``: rewrite the packaged design files from their builders."""

import sys

from . import build

for p in build(sys.argv[1] if len(sys.argv) > 1 else None):
    print(f"wrote {p}")
