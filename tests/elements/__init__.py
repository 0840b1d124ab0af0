"""Per-element tests (a package, so their module names cannot clash with others)."""
