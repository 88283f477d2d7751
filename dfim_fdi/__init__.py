"""DFIM-specific parts: V/Hz-driven doubly fed induction motor simulator, its data
pipeline, presets and the seed-000 reproduction (docs/method.md §2–§4)."""
