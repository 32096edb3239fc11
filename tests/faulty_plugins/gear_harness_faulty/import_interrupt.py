"""A plugin module that raises ``KeyboardInterrupt`` when imported (issue 20, item 2)."""

raise KeyboardInterrupt
