"""A plugin module that raises ``SystemExit(0)`` when imported (issue 20, item 2)."""

raise SystemExit(0)
